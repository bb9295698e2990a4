# Copyright 2026 ff_snap_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Norm-optimal ILC with basis functions: offline, and over ROS."""

from ff_snap_ros.apps import tuner
from ff_snap_ros.core import experiment, ilc, loop
from ff_snap_ros.core.plant import PlantOptions
import numpy as np
import pytest

ORDERS = (1, 2, 4)


def rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


@pytest.fixture(scope='module')
def paper():
    return experiment.paper_setup()


@pytest.fixture(scope='module')
def mismatched():
    return experiment.paper_setup(mass_scale=(1.2,), frequency_scale=(0.9,))


@pytest.mark.parametrize('diff', ['bd', 'mr'])
def test_exact_model_reaches_optimum_in_three_trials(paper, diff):
    res = tuner.learn(paper, diff, trials=4, ros=False, progress=None)
    e0 = ilc.trial_error(loop.run(paper))
    g = res['gradient']
    th_ls = np.linalg.lstsq(g, e0, rcond=None)[0]
    e_ls = rms(e0 - g @ th_ls)
    assert min(res['errors'][:4]) <= 1.01 * e_ls
    assert res['errors'][1] <= 1.01 * e_ls        # from theta = 0: 1 trial
    th = res['thetas'][-1]
    m, d = paper.nominal.m, paper.theta()[0, 2]
    if diff == 'mr':
        assert abs(th[1] / m - 1) < 0.01          # mass within 1 %
        assert abs(th[2] / d - 1) < 0.03          # D within 3 %
    else:
        # bd's acceleration basis is half a sample late; the learned snap
        # and a negative "friction" absorb it: theta_s lands ~10 % high.
        assert 0.05 < th[2] / d - 1 < 0.15
        assert th[0] < 0
    assert res['lower_bound_rms'] < min(res['errors'])


def test_lower_bound_is_below_every_basis_result(paper):
    _, e_star = ilc.lower_bound(paper)
    for diff in ('bd', 'mr', 'sampled'):
        res = tuner.learn(paper, diff, trials=2, ros=False, progress=None)
        assert rms(e_star) < min(res['errors'])
    _, e_on = ilc.lower_bound(paper, on_sample=True)
    assert rms(e_on) <= rms(e_star[:, ::paper.substeps]) * (1 + 1e-9)


def test_model_based_converges_monotonically_under_mismatch(mismatched):
    """+20 % mass, -10 % resonance: still monotone, near the true optimum."""
    res = tuner.learn(mismatched, 'mr', trials=10, ros=False, progress=None,
                      w_delta=0.1)
    errs = res['errors']
    assert all(b <= a for a, b in zip(errs, errs[1:])), errs
    e0 = ilc.trial_error(loop.run(mismatched))
    data = tuner.learn(mismatched, 'mr', trials=2, gradient='data',
                       ros=False, progress=None)
    g_true = data['gradient']
    e_true = rms(e0 - g_true @ np.linalg.lstsq(g_true, e0, rcond=None)[0])
    assert errs[-1] < 1.3 * e_true, (errs[-1], e_true)
    assert 0 < res['radius'] < 1


def test_data_driven_converges_to_true_optimum(mismatched):
    res = tuner.learn(mismatched, 'mr', trials=4, gradient='data',
                      ros=False, progress=None)
    # The true least-squares optimum, from the true loop's injection trials.
    e0 = ilc.trial_error(loop.run(mismatched))
    g_true = res['gradient']
    th_ls = np.linalg.lstsq(g_true, e0, rcond=None)[0]
    np.testing.assert_allclose(res['thetas'][-1], th_ls, rtol=1e-6)
    # ... and it is not the model-based fixed point.
    g_model = ilc.model_gradient(mismatched, ORDERS, 'mr')
    assert not np.allclose(g_model, g_true, rtol=1e-2)
    # The learned mass is the true (mismatched) one.
    assert abs(res['thetas'][-1][1] / (1.2 * 4e-4) - 1) < 0.01


def test_noise_spread_over_seeds(paper):
    thetas = []
    for seed in range(4):
        noisy = experiment.paper_setup(options=PlantOptions(noise_std=1e-6,
                                                            seed=seed))
        res = tuner.learn(noisy, 'mr', trials=3, ros=False, progress=None)
        thetas.append(res['thetas'][-1])
    thetas = np.array(thetas)
    mean, spread = thetas.mean(axis=0), thetas.std(axis=0)
    clean = tuner.learn(paper, 'mr', trials=3, ros=False,
                        progress=None)['thetas'][-1]
    # Seeded: a repeat gives the same theta; different seeds differ a bit.
    assert np.all(spread[1:] > 0)
    assert np.all(np.abs(mean[1:] - clean[1:]) < 0.05 * np.abs(clean[1:]))
    assert np.all(spread[1:] < 0.05 * np.abs(clean[1:]))


@pytest.mark.parametrize('kwargs,msg', [
    (dict(w_delta=-0.9), 'singular or indefinite'),
    (dict(w_theta=-2.0), 'singular or indefinite'),
    (dict(w_delta=float('nan')), 'must be finite'),
    (dict(we=-1.0), 'non-negative'),
])
def test_divergent_or_invalid_weights_are_refused(paper, kwargs, msg):
    g = ilc.model_gradient(paper, ORDERS, 'mr')
    with pytest.raises(ValueError, match=msg):
        ilc.Learner(g, **kwargs)


def test_divergence_is_detected():
    with pytest.raises(ValueError, match='diverge: spectral radius'):
        ilc.divergence_check(np.array([[1.2, 0.0], [0.0, 0.1]]))
    assert ilc.divergence_check(np.diag([0.5, -0.3])) == pytest.approx(0.5)


def test_update_closed_form(paper):
    """theta_{j+1} = Q theta_j + L e_j, and the fixed point."""
    g = ilc.model_gradient(paper, ORDERS, 'mr')
    learner = ilc.Learner(g, w_theta=0.01, w_delta=0.3)
    rng = np.random.default_rng(0)
    th = rng.normal(size=3) * [1e-5, 1e-4, 1e-9]
    e = rng.normal(size=g.shape[0]) * 1e-4
    np.testing.assert_allclose(learner.update(th, e),
                               learner.q @ th + learner.l @ e, rtol=1e-9)
    assert learner.radius < 1
    e0 = ilc.trial_error(loop.run(paper))
    th_inf = learner.optimum(e0)
    # Iterating on the model loop converges to it.
    t = np.zeros(3)
    for _ in range(60):
        t = learner.update(t, e0 - g @ t)
    np.testing.assert_allclose(t, th_inf, rtol=1e-6)


def test_mr_basis_is_periodic_so_shift_invariance_is_wrong():
    """
    Show that the gradient of a delayed reference is not the delayed one.

    For bd (time-invariant) delaying the reference by one sample delays
    each column of G = J Psi by one sample; for mr (period n) it does not,
    so G must be computed for the actual reference, never by shifting a
    time-invariant response.  The move has d = 3e5 so that its switching
    instants are off the sample grid.  (With the paper move, whose snap
    switches on the grid, Psi_mr^4 is exactly the sampled snap and only
    the acceleration column shows the effect, by 0.26 %.)
    """
    mv = dict(d=3e5)
    base = experiment.paper_setup(move=mv)
    late = experiment.paper_setup(
        move=dict(mv, start_delay=base.move['start_delay'] + base.ts),
        samples=base.samples)
    n = base.substeps
    rel = {}
    for diff in ('bd', 'mr'):
        g0 = ilc.model_gradient(base, ORDERS, diff)
        g1 = ilc.model_gradient(late, ORDERS, diff)
        shifted = np.zeros_like(g0)
        shifted[n:] = g0[:-n]
        rel[diff] = [np.abs(g1[:, c] - shifted[:, c]).max()
                     / np.abs(g1[:, c]).max() for c in range(3)]
    assert max(rel['bd']) < 1e-9, rel
    assert rel['mr'][0] < 1e-9                      # sampled velocity
    assert rel['mr'][1] > 1e-3 and rel['mr'][2] > 1e-2, rel


def test_on_sample_learning_uses_only_samples(paper):
    res = tuner.learn(paper, 'mr', trials=2, ros=False, on_sample=True,
                      progress=None)
    assert res['gradient'].shape[0] == paper.samples


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('gradient', ['model', 'data'])
def test_ros_trials_equal_offline(domain_id, tmp_path, mismatched,
                                  gradient):
    kwargs = dict(trials=3, gradient=gradient, w_delta=0.2, progress=None)
    offline = tuner.learn(mismatched, 'mr', ros=False, **kwargs)
    ros = tuner.learn(mismatched, 'mr', ros=True, out=str(tmp_path),
                      domain_id=domain_id, **kwargs)
    np.testing.assert_allclose(ros['gradient'], offline['gradient'],
                               rtol=0, atol=1e-9 * np.abs(
                                   offline['gradient']).max())
    for a, b in zip(ros['thetas'], offline['thetas']):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-30)
    np.testing.assert_allclose(ros['errors'], offline['errors'], rtol=1e-9)
