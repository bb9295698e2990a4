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

"""Matrix theta on the coupled stage: lifted loop, LS, ILC, PTC."""

from ff_snap_ros.core import coupled, experiment, ilc, loop, mimo
import numpy as np
import pytest

ONE = coupled.CoupledStage(shape=((1.0,),))
STAGE = coupled.CoupledStage()
LAYOUT = ('viscous', 'mass', 'snap')


def _rms(e):
    return np.sqrt(np.mean(np.asarray(e) ** 2, axis=-1))


@pytest.fixture(scope='module')
def one_axis():
    setup = mimo.coupled_setup(ONE, scale=(1.0,))
    return setup, mimo.LiftedLoop(setup)


@pytest.fixture(scope='module')
def stage():
    setup = mimo.coupled_setup(STAGE)
    return setup, mimo.LiftedLoop(setup)


def test_one_axis_loop_equals_the_paper_loop(one_axis):
    """The coupled pipeline with one axis reproduces the paper's mr run."""
    setup, _ = one_axis
    psi = mimo.reference_bases(setup, (1, 2, 4), 'mr')
    theta = mimo.physical_theta(ONE, LAYOUT)
    res = loop.run(setup, loop.ArrayFeedforward(theta @ psi))
    ref = loop.run_method(experiment.paper_setup(), 'mr')
    np.testing.assert_allclose(res.e_fine, ref.e_fine, rtol=0, atol=1e-15)


def test_one_axis_least_squares_and_bound_are_the_package_ones(one_axis):
    setup, lifted = one_axis
    paper = experiment.paper_setup()
    psi = mimo.reference_bases(setup, (1, 2, 4), 'mr')
    theta = lifted.least_squares(psi, mimo.structure_mask(1, 3, 'full'))
    expect, _ = ilc.converged(paper, (1, 2, 4), 'mr')
    np.testing.assert_allclose(theta, expect, rtol=1e-6)
    _, e_star = ilc.lower_bound(paper)
    np.testing.assert_allclose(lifted.lower_bound()[1], e_star, atol=1e-13)


def test_lifted_loop_predicts_the_simulation(stage):
    setup, lifted = stage
    rng = np.random.default_rng(0)
    u = rng.standard_normal((2, setup.samples)) * 1e-3
    res = loop.run(setup, loop.ArrayFeedforward(u))
    np.testing.assert_allclose(lifted.error(u), res.e_fine, atol=1e-15)


def test_data_driven_gradient_is_the_model_one(stage):
    setup, lifted = stage
    psi = mimo.modal_bases(setup, *STAGE.zero_polynomial()[1:])
    mask = mimo.structure_mask(2, 3, 'full') & np.any(psi != 0, axis=1)
    np.testing.assert_allclose(mimo.trial_gradient(setup)(psi, mask),
                               lifted.gradient(psi, mask), rtol=0,
                               atol=1e-12 * np.abs(lifted.gradient(
                                   psi, mask)).max())


def test_rational_modal_basis_meets_the_goal(stage):
    """Physical Theta with the zero polynomial: <= 7e-6 on both axes."""
    setup, lifted = stage
    theta = mimo.physical_theta(STAGE, LAYOUT)
    rational = mimo.modal_bases(setup, *STAGE.zero_polynomial()[1:])
    polynomial = mimo.reference_bases(setup, (1, 2, 4), 'mr')
    good = _rms(lifted.error(theta @ rational))
    low = _rms(lifted.error(theta @ polynomial))
    assert np.all(good < 2e-6)
    assert np.all(low > 1e-5)            # the low-frequency extension


def test_ilc_converges_to_least_squares(stage):
    setup, lifted = stage
    psi = mimo.modal_bases(setup, *STAGE.zero_polynomial()[1:])
    mask = mimo.structure_mask(2, 3, 'full')
    best = _rms(lifted.error(lifted.least_squares(psi, mask) @ psi))
    thetas, errors = mimo.ilc_trials(setup, psi, mask, lifted.gradient,
                                     trials=6, w_delta=1e-2)
    assert _rms(errors[0])[0] > 1e-3
    np.testing.assert_allclose(_rms(errors[-1]), best, rtol=1e-3)


def test_ptc_tracks_at_frame_instants_open_loop(stage):
    setup, _ = stage
    frame, _, _ = mimo.ptc_frame(STAGE, setup.ts)
    assert frame == 4
    u = mimo.ptc_inputs(setup)
    plants = setup.make_plants()
    r = setup.reference.evaluate(np.arange(setup.samples) * setup.ts)[..., 0]
    y = np.zeros_like(r)
    for k in range(setup.samples):
        y[:, k] = plants.outputs()
        plants.step(u[:, k])
    np.testing.assert_allclose(y[:, ::frame], r[:, ::frame], atol=1e-11)


def test_learned_denominator_near_the_bound(one_axis):
    setup, lifted = one_axis
    start = np.poly([-7.0, -0.9, -0.1])[1:]
    coef, theta = mimo.fit_denominator(
        lifted, mimo.sampled_denominator(setup, (2, 3, 4)), start, 3,
        iterations=200)
    psi = mimo.sampled_rational_psi(setup, (2, 3, 4), mimo.roots_of(coef))
    bound = _rms(lifted.lower_bound()[1])
    assert _rms(lifted.error(theta @ psi)) < 1.5 * bound


@pytest.mark.parametrize('name', ['mr', 'bd'])
def test_matrix_stream_equals_the_batch(stage, name):
    """The streaming matrix feedforward in the loop = Theta Psi (batch)."""
    setup, lifted = stage
    rng = np.random.default_rng(2)
    psi = mimo.reference_bases(setup, (1, 2, 4), name)
    theta = mimo.physical_theta(STAGE, LAYOUT) * (
        1 + 0.1 * rng.standard_normal((2, 6)))
    ff = mimo.MatrixFeedforwardStream(2, setup.ts, theta, (1, 2, 4), name)
    res = loop.run(setup, ff)
    batch = theta @ psi
    np.testing.assert_allclose(res.u_ff, batch, rtol=0,
                               atol=1e-12 * np.abs(batch).max())
    np.testing.assert_allclose(res.e_fine, lifted.error(theta @ psi),
                               atol=1e-15)


def test_matrix_stream_diagonal_is_the_package_stream():
    setup = experiment.paper_setup(2, scale=(1.0, 0.5))
    theta = setup.theta()
    diag = np.zeros((2, 6))
    diag[0, :3], diag[1, 3:] = theta[0], theta[1]
    ff = mimo.MatrixFeedforwardStream(2, setup.ts, diag)
    expect = loop.run_method(setup, 'mr').u_ff
    np.testing.assert_allclose(loop.run(setup, ff).u_ff, expect, rtol=0,
                               atol=1e-13 * np.abs(expect).max())


def test_matrix_stream_switches_theta_on_a_superframe():
    setup = mimo.coupled_setup(STAGE)
    a = mimo.physical_theta(STAGE, LAYOUT)
    ff = mimo.MatrixFeedforwardStream(2, setup.ts, a)
    x = loop.reference_samples(setup.reference, setup.ts, 40)
    out = {}
    for k in range(40):
        if k == 14:
            ff.set_theta(2 * a)
        first, vals = ff.push(x[:, k])
        for c in range(vals.shape[1]):
            out[first + c] = vals[:, c]
    psi = mimo.reference_bases(setup, (1, 2, 4), 'mr')
    switch = min(i for i in out if not np.allclose(
        out[i], a @ psi[:, i], rtol=1e-9, atol=1e-12))
    assert switch % ff.superframe == 0
    scale = np.abs(a @ psi).max()
    for i, v in out.items():
        np.testing.assert_allclose(v, (2 * a if i >= switch else a)
                                   @ psi[:, i], rtol=0, atol=1e-12 * scale)
    with pytest.raises(ValueError, match='theta'):
        ff.set_theta(np.ones(5))
