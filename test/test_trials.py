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

"""The maths of trials on a live loop (core.trials), without ROS."""

import numpy as np
import pytest

from ff_snap_ros.core import experiment, ilc, loop
from ff_snap_ros.core import trials as tr
from ff_snap_ros.core.errors import ConfigurationError

DELAY = experiment.realtime_delay()


def mismatched(**kw):
    return experiment.paper_setup(mass_scale=(1.2,), frequency_scale=(0.9,),
                                  actuation_delay=DELAY, **kw)


def test_plan_trial_is_the_move_as_a_goal_from_rest():
    setup = mismatched()
    plan = tr.plan_trial(setup)
    np.testing.assert_array_equal(plan.goal.targets, [[0.05], [0.0]])
    np.testing.assert_array_equal(plan.start, [0.0])
    t = np.arange(plan.samples) * setup.ts
    r = plan.reference.evaluate(t)[0, :, 0]
    # At rest before the switch (on the actuation grid: pre Ts + D) ...
    assert np.all(r[:plan.pre + 1] == 0.0)
    assert r.max() == pytest.approx(0.05, abs=1e-12)
    # ... and back at the start for the tail.
    assert np.all(np.abs(r[-tr.TAIL:]) <= 1e-15)
    assert plan.pre % 4 == 0


def test_window_alignment_and_missing_samples():
    rows = {10: np.array([1.0]), 11: np.array([2.0]), 13: np.array([4.0])}
    v, missing = tr.window(rows, 10, 5, (1,))
    assert missing == 2
    np.testing.assert_array_equal(v[:, 0], [1, 2, np.nan, 4, np.nan])
    r = {k: np.array([k * 1.0, -k]) for k in range(20)}
    y = {k: np.array([0.5 * k, 0.0]) for k in range(20) if k != 7}
    e, missing = tr.sample_error(r, y, 5, 4, 2)
    assert missing == 1
    # Joint-major, as ilc.trial_error lays an error out.
    np.testing.assert_array_equal(e, [2.5, 3, np.nan, 4, -5, -6, np.nan,
                                      -8])


def test_fine_error_lays_periods_out_as_the_offline_loop():
    setup = experiment.paper_setup(samples=12)
    res = loop.run(setup)
    n = setup.substeps
    rows = {100 + k: res.e_fine[:, k * n:(k + 1) * n].T for k in range(12)}
    e, missing = tr.fine_error(rows, 100, 12, n, 1)
    assert missing == 0
    np.testing.assert_array_equal(e, ilc.trial_error(res))


def test_settled():
    ts = 5e-3
    y = np.zeros((20, 1))
    r = np.zeros((20, 1))
    assert tr.settled(y, r, r, ts, 1e-6, 1e-4)
    noisy = y + np.random.default_rng(0).normal(0, 5e-7, y.shape)
    assert tr.settled(noisy, r, r, ts, 1e-6, 1e-4)      # RMS, not max
    assert not tr.settled(y + 2e-6, r, r, ts, 1e-6, 1e-4)
    ramp = np.arange(20.0)[:, None] * 1e-3 * ts       # 1e-3 rad/s
    assert not tr.settled(ramp, ramp, r, ts, 1e-6, 1e-4)
    assert not tr.settled(y, r, r + 1e-3, ts, 1e-6, 1e-4)
    assert not tr.settled(y[:1], r[:1], r[:1], ts, 1e-6, 1e-4)
    assert not tr.settled(y * np.nan, r, r, ts, 1e-6, 1e-4)


def test_trust_region_scales_the_step_and_keeps_its_direction():
    g = np.array([[2.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    theta = np.array([1.0, 0.0])                 # |G theta| = 2
    same, f = tr.trust_region(theta, [1.5, 0.0], g, 0.5)
    assert f == 1.0 and np.array_equal(same, [1.5, 0.0])
    cut, f = tr.trust_region(theta, [3.0, 2.0], g, 0.5)
    step = np.array([2.0, 2.0])
    assert f == pytest.approx(1.0 / np.linalg.norm(g @ step))
    np.testing.assert_allclose(cut, theta + f * step)
    assert np.linalg.norm(g @ (cut - theta)) == pytest.approx(1.0)
    # From theta = 0 the error gives the room.
    zero, f = tr.trust_region([0.0, 0.0], [1.0, 0.0], g, 1.0,
                              error=[3.0, 0.0, 0.0])
    assert f == 1.0 and np.array_equal(zero, [1.0, 0.0])
    with pytest.raises(ConfigurationError):
        tr.trust_region(theta, theta, g, 0.0)


def test_difference_trials_give_the_injection_gradient():
    """Two trials on the move (theta, theta + alpha e_b) = injection."""
    setup = mismatched()
    plan = tr.plan_trial(setup)
    s, ref, orders = plan.setup, plan.reference, (1, 2, 4)
    theta0 = s.theta(orders)
    g_model = ilc.model_gradient(s, orders, 'mr', reference=ref)
    alpha = tr.injection_sizes(g_model, theta0, 1, 3, 0.5)
    assert np.all(alpha > 0)
    base = ilc.trial_error(loop.run_method(s, 'mr', theta=theta0,
                                           reference=ref))

    def trial(_, b):
        th = theta0.copy()
        th[:, b] += alpha[:, b]
        e = ilc.trial_error(loop.run_method(s, 'mr', theta=th,
                                            reference=ref))
        return tr.injection_error(base, e, alpha[:, b], 1)

    def injection(_, b):
        th = np.zeros((1, 3))
        th[0, b] = 1.0
        return ilc.trial_error(loop.run_method(s, 'mr', theta=th,
                                               injection=True,
                                               reference=ref))
    g_diff = ilc.model_gradient(s, orders, 'mr', injection_run=trial)
    g_inj = ilc.model_gradient(s, orders, 'mr', injection_run=injection)
    for b in range(3):
        col = g_inj[:, b]
        assert np.abs(g_diff[:, b] - col).max() <= 1e-6 * np.abs(col).max()
    # The true plant's gradient is not the nominal one (the mismatch).
    assert np.abs(g_inj[:, 1] - g_model[:, 1]).max() > \
        0.05 * np.abs(g_model[:, 1]).max()


def test_injection_sizes_refuse_a_basis_without_effect():
    g = np.array([[1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(ConfigurationError):
        tr.injection_sizes(g, [1.0, 1.0], 1, 2, 0.5)
    with pytest.raises(ConfigurationError):
        tr.injection_sizes(np.eye(2), [0.0, 0.0], 1, 2, 0.5)


def test_counter_increase():
    before = {'/a': {'missed': '3', 'clamped': '0'}, '/b': {'missed': '1'}}
    after = {'/a': {'missed': '5', 'clamped': '1'}, '/b': {'missed': '1'},
             '/c': {'commands_late': '2'}}
    assert tr.counter_increase(before, after, ('missed',)) == 2
    assert tr.counter_increase(before, after, tr.DIAGNOSTIC_MISSES) == 4
    assert tr.counter_increase(before, after, tr.DIAGNOSTIC_LIMITS) == 1
    # A node that restarted counts from zero again.
    assert tr.counter_increase({'/a': {'missed': '9'}},
                               {'/a': {'missed': '2'}}, ('missed',)) == 2


def test_rms_ignores_missing_points():
    assert tr.rms([3.0, np.nan, 4.0]) == pytest.approx(np.sqrt(12.5))
    assert np.isnan(tr.rms([np.nan]))


def _ilc_trials(setup, plan, g, n, orders=(1, 2, 4)):
    """Thetas and on-sample errors of n offline ILC trials on the twin."""
    s, ref = plan.setup, plan.reference
    learner = ilc.Learner(g)
    thetas, errors = [s.theta(orders).reshape(-1)], []
    for _ in range(n):
        errors.append(ilc.trial_error(loop.run_method(
            s, 'mr', theta=thetas[-1].reshape(1, -1), orders=orders,
            reference=ref), on_sample=True))
        nxt, _ = tr.trust_region(thetas[-1], learner.update(
            thetas[-1], errors[-1]), g, 0.5, errors[-1])
        thetas.append(nxt)
    return thetas, errors


def test_a_jump_of_the_rms_is_told_from_learning():
    """
    Pass every trial of a mismatched ILC, catch one 10x worse.

    Every trial of the ILC passes the jump test, with 1 urad of noise as
    well; a trial 10x worse than the one before (as a disturbed trial on
    the loaded machine came out, with 1 missed sample) does not.
    """
    setup = mismatched()
    plan = tr.plan_trial(setup)
    g = ilc.model_gradient(plan.setup, (1, 2, 4), 'mr', True,
                           reference=plan.reference)
    thetas, errors = _ilc_trials(setup, plan, g, 6)
    rng = np.random.default_rng(1)
    for j in range(5):
        bound = tr.jump_bound(errors[j], g, thetas[j + 1] - thetas[j])
        noisy = errors[j + 1] + rng.normal(0, 1e-6, errors[j + 1].shape)
        assert tr.rms(errors[j + 1]) < bound and tr.rms(noisy) < bound, j
        if j >= 2:          # converging: the steps are small
            assert 10 * tr.rms(errors[j]) > bound, j
    # The bound grows with the step the gradient predicts.
    step = thetas[1] - thetas[0]
    assert tr.jump_bound(errors[0], g, 2 * step) > \
        tr.jump_bound(errors[0], g, step)
    assert tr.jump_bound(errors[0], g, 0 * step) == pytest.approx(
        tr.JUMP_FACTOR * tr.rms(errors[0]))
    with pytest.raises(ConfigurationError):
        tr.jump_bound(errors[0], g, step, factor=1.0)


def test_effort_scale_shrinks_a_step_to_the_limit():
    u0 = np.array([[0.5, -0.2, 0.0]])
    u1 = np.array([[1.5, -0.6, 0.1]])
    assert tr.effort_scale(u0, u1, 2.0) == 1.0
    s = tr.effort_scale(u0, u1, 1.0)
    assert s == pytest.approx(0.5)
    assert np.abs(u0 + s * (u1 - u0)).max() == pytest.approx(1.0)
    # Negative efforts bound it too, and a start beyond the limit refuses.
    assert tr.effort_scale(-u0, -u1, 1.0) == pytest.approx(0.5)
    assert tr.effort_scale(u0, u1, 0.4) is None
    assert tr.effort_scale(u0, u0, 0.5) == 1.0


def test_predicted_effort_is_affine_in_theta_on_the_nominal_model():
    setup = mismatched()
    plan = tr.plan_trial(setup)
    th = setup.theta((1, 2, 4)).reshape(-1)
    u0, u1, u2 = (tr.predicted_effort(plan, 'mr', k * th, (1, 2, 4))
                  for k in (1.0, 1.5, 1.25))
    assert u0.shape == (1, plan.samples)
    np.testing.assert_allclose(u2, 0.5 * (u0 + u1),
                               atol=1e-12 * np.abs(u1).max())
    # On the nominal model: the mismatch of the setup's plant plays no
    # part (the same with the true plant = nominal).
    same = tr.predicted_effort(tr.plan_trial(experiment.paper_setup(
        actuation_delay=DELAY)), 'mr', th, (1, 2, 4))
    np.testing.assert_allclose(u0, same, atol=1e-15)
    s = tr.effort_scale(u0, u1, 0.9 * np.abs(u1).max())
    assert 0.0 < s < 1.0


def test_stream_keeps_the_last_samples_in_constant_time():
    from ff_snap_ros.apps.trials import Stream
    rows = Stream(keep=10)
    for k in range(100, 150):
        if k != 120:                            # a sample that never came
            rows.put(k, k)
    assert rows.newest == 149
    # Each row goes when the one `keep` later comes: 110 stays, as 120
    # never came, until the rows of such gaps exceed `keep`.
    assert sorted(rows) == [110] + list(range(140, 150))
    rows.put(120, 0)                            # an old one: newest stays
    assert rows.newest == 149
    for k in range(150, 400, 2):                # every other one missing
        rows.put(k, k)
    # Never more than 2 keep rows, and the last keep samples all there.
    assert len(rows) <= 20 and set(range(390, 399, 2)) <= set(rows)
    assert rows.newest == 398
