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

"""The coupled stage: its modes, zeros, inverse and exact simulation."""

import math

from ff_snap_ros.core import coupled, paper
from ff_snap_ros.core import plant as pl
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import eig

STAGE = coupled.CoupledStage()
W = paper.MODAL['omega'][0]
ZETA = paper.MODAL['zeta'][0]
M = paper.MODAL['m']


def test_eigenmodes_closed_form():
    """Four rigid-body poles at 0 and the mode's pair, seen through c."""
    a, b, c = STAGE.state_space()
    lam, vec = eig(a)
    rigid = np.abs(lam) < 1e-9
    assert rigid.sum() == 4
    flex = lam[~rigid]
    expect = -ZETA * W + 1j * W * math.sqrt(1 - ZETA ** 2)
    np.testing.assert_allclose(sorted(flex.imag), [-expect.imag, expect.imag],
                               rtol=1e-12)
    np.testing.assert_allclose(flex.real, [expect.real] * 2, rtol=1e-12)
    # The mode is seen by both encoders in the ratio of its shape.
    seen = c @ vec[:, ~rigid][:, 0]
    assert seen[1] / seen[0] == pytest.approx(0.7, rel=1e-12)
    # Both motors drive it in the same ratio (reciprocity: G symmetric).
    w = np.array([1.0, 50.0, W, 900.0])
    g = STAGE.frequency_response(w)
    np.testing.assert_allclose(g[:, 0, 1], g[:, 1, 0], rtol=1e-14)


def test_frequency_response_is_the_state_space():
    a, b, c = STAGE.state_space()
    for w in (3.0, 120.0, W * 1.01, 2000.0):
        g = c @ np.linalg.solve(1j * w * np.eye(a.shape[0]) - a, b)
        np.testing.assert_allclose(g, STAGE.frequency_response(w),
                                   rtol=1e-10)


def test_one_axis_is_the_paper_stage():
    one = coupled.CoupledStage(shape=((1.0,),))
    w = np.array([2.0, 100.0, W, 1500.0])
    np.testing.assert_allclose(one.frequency_response(w)[:, 0, 0],
                               pl.ModalModel().frequency_response(w),
                               rtol=1e-13)
    assert one.snap_matrix()[0, 0] == pytest.approx(
        pl.ModalModel().physical_theta((4,))[0], rel=1e-13)
    np.testing.assert_allclose(one.transmission_zeros(),
                               [-W / (2 * ZETA)], rtol=1e-12)


def test_inverse_and_zeros_closed_form():
    """``G^-1 = m s^2 I + D s^4 / q~(s)``; the zeros are q~'s roots."""
    d = STAGE.snap_matrix()
    q = STAGE.zero_polynomial()
    c = np.array([1.0, 0.7])
    np.testing.assert_allclose(d, M * np.outer(c, c) / W ** 2, rtol=1e-13)
    assert q[2] == pytest.approx((1 - 1.49) / W ** 2, rel=1e-13)
    for w in (5.0, 200.0, 700.0):
        s = 1j * w
        inv = M * s * s * np.eye(2) + d * s ** 4 / np.polyval(q[::-1], s)
        np.testing.assert_allclose(np.linalg.inv(STAGE.frequency_response(w)),
                                   inv, rtol=1e-9)
    zeros = STAGE.transmission_zeros()
    # One zero in the right half plane, about w / 0.7 (78 Hz).
    assert zeros.max() == pytest.approx(491.6766, rel=1e-6)
    assert zeros.min() == pytest.approx(-477.8280, rel=1e-6)
    a, b, cc = STAGE.state_space()
    for z in zeros:
        g = cc @ np.linalg.solve(z * np.eye(6) - a, b)
        assert abs(np.linalg.det(g)) < 1e-9 * np.linalg.norm(g) ** 2


def test_simulation_is_exact():
    """The ZOH simulation against an independent ODE solution."""
    plants = coupled.CoupledPlants(STAGE, substeps=5)
    a, b, c = STAGE.state_space()
    rng = np.random.default_rng(3)
    u = rng.standard_normal((6, 2)) * 1e-3
    fine = np.concatenate([plants.step(uk).copy() for uk in u], axis=1)
    t = np.arange(30) * 1e-3
    sol = solve_ivp(lambda tt, x: a @ x + b @ u[min(int(tt / 5e-3), 5)],
                    (0, 0.03), np.zeros(6), t_eval=t, rtol=1e-12,
                    atol=1e-18, max_step=1e-4)
    np.testing.assert_allclose(fine, c @ sol.y, atol=1e-13)


def test_whole_sample_delay_and_phase_refused():
    late = coupled.CoupledPlants(STAGE, actuation_delay=paper.TS)
    now = coupled.CoupledPlants(STAGE)
    u = np.array([1e-3, -2e-3])
    late.step(u)
    np.testing.assert_allclose(late.outputs(), 0.0)
    late.step(np.zeros(2))
    now.step(u)
    np.testing.assert_allclose(late.outputs(), now.outputs(), rtol=1e-15)
    with pytest.raises(ValueError, match='whole'):
        coupled.CoupledPlants(STAGE, actuation_delay=1e-3)


@pytest.mark.parametrize('kwargs', [dict(m=0.0), dict(zeta=(-0.1,)),
                                    dict(shape=((1.0, 0.7), (1.0, 0.0)))])
def test_bad_parameters(kwargs):
    with pytest.raises(ValueError):
        coupled.CoupledStage(**kwargs)


def test_sampled_zeros():
    """The ZOH zeros: -1 of the rigid direction c' u = 0, and 16.7."""
    z = STAGE.sampled_zeros(paper.TS)
    np.testing.assert_allclose(z, [0.06869074, -0.9801608, -1.0,
                                   16.70066541], rtol=1e-6)
    a, b, c = STAGE.state_space()
    phi, gam = pl.zoh(a, b, paper.TS)
    for zi in z:
        g = c @ np.linalg.solve(zi * np.eye(6) - phi, gam)
        assert abs(np.linalg.det(g)) < 1e-8 * np.linalg.norm(g) ** 2
    # One axis: the roots of the paper's N_d(z).
    one = coupled.CoupledStage(shape=((1.0,),))
    np.testing.assert_allclose(one.sampled_zeros(paper.TS),
                               [-0.11684747, -0.97200108, -7.88110741],
                               rtol=1e-6)
