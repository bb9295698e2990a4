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

"""Rational bases: the filtered acceleration and the sampled-data inverse."""

from ff_snap_ros.core import experiment, paper, rational
from ff_snap_ros.core import plant as pl
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

SETUP = experiment.paper_setup()
REF = SETUP.reference
SEQ = REF.sequences[0]
TIMES = np.arange(0, 200) * paper.TS


def _r2(t):
    return SEQ.evaluate(np.array([t]))[0, 2]


@pytest.mark.parametrize('a1, a2', [(2e-3, 0.0), (2 * 0.3 / 300, 1 / 300 ** 2),
                                    (4e-3, 2e-6)])
def test_stable_filter_against_an_ode_solver(a1, a2):
    times = TIMES[:50]                      # the first move and its stop
    w = rational.filtered_acceleration(REF, times, a1, a2)[0]
    if a2:
        def rhs(t, x):
            return [x[1], (_r2(t) - x[0] - a1 * x[1]) / a2]
        sol = solve_ivp(rhs, (0, times[-1]), [0.0, 0.0], t_eval=times,
                        rtol=1e-10, atol=1e-12, max_step=5e-4)
        np.testing.assert_allclose(w, sol.y.T, atol=2e-7 * np.abs(w).max())
    else:
        sol = solve_ivp(lambda t, x: [(_r2(t) - x[0]) / a1], (0, times[-1]),
                        [0.0], t_eval=times, rtol=1e-10, atol=1e-12,
                        max_step=5e-4)
        np.testing.assert_allclose(w[:, 0], sol.y[0],
                                   atol=2e-7 * np.abs(w).max())


def test_right_half_plane_root_is_the_non_causal_solution():
    """q~ of the coupled stage: the root at +p is integrated backward."""
    a1, a2 = 5.89462752e-05, -4.25646262e-06
    roots, res = rational.partial_fractions(a1, a2)
    w = rational.filtered_acceleration(REF, TIMES, a1, a2)[0]
    for k in (13, 40):
        t = TIMES[k]
        expect = 0.0
        for p, r in zip(roots.real, res.real):
            if p < 0:
                val = quad(lambda s: np.exp(p * (t - s)) * _r2(s), 0, t,
                           limit=400, points=SEQ.breakpoints[
                               SEQ.breakpoints < t])[0]
            else:
                val = -quad(lambda s: np.exp(p * (t - s)) * _r2(s), t,
                            t + 0.05, limit=400, points=SEQ.breakpoints[
                                (SEQ.breakpoints > t)
                                & (SEQ.breakpoints < t + 0.05)])[0]
            expect += r * val
        assert w[k, 0] == pytest.approx(expect, abs=1e-9 * np.abs(w).max())


def test_stable_inverse_inverts():
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.standard_normal(60), np.zeros(60)])
    roots = np.array([-7.9, -0.97, -0.12])
    y = rational.stable_inverse(v, roots)
    coef = np.poly(roots).real[::-1]          # ascending powers of z
    # prod(z - z_i) y [k] = sum_j coef_j y[k + j]
    back = sum(c * y[j:j + 100] for j, c in enumerate(coef))
    np.testing.assert_allclose(back, v[:100], atol=1e-10)


def test_rigid_body_sampled_theta_is_the_mass():
    rigid = pl.StateSpaceModel()
    theta, roots = rational.sampled_theta(rigid, paper.TS, (2, 3, 4))
    np.testing.assert_allclose(theta, [paper.MODAL['m'], 0.0, 0.0],
                               atol=1e-15)
    np.testing.assert_allclose(roots, [-1.0], rtol=1e-12)


def test_sampled_inverse_tracks_every_sample_open_loop():
    """With the model's sampling zeros y[k] = r[k] at every sample."""
    model = pl.ModalModel()
    theta, roots = rational.sampled_theta(model, paper.TS, (2, 3, 4))
    assert theta[0] == pytest.approx(paper.MODAL['m'], rel=1e-9)
    kk = SETUP.samples
    r = REF.evaluate(np.arange(kk + 8) * paper.TS)[0, :, 0]
    u = theta @ rational.sampled_rational_bases(r, paper.TS, (2, 3, 4),
                                                roots)
    sim = pl.PlantSimulator(model)
    y = []
    for k in range(kk):
        y.append(sim.y)
        sim.step(u[k])
    np.testing.assert_allclose(y, r[:kk], atol=1e-12)
