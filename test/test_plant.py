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

"""Tests of the modal model and the exact sampled-data simulator."""

import math

import numpy as np
import pytest

from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import plant as pl

TS = 5e-3


def one_mode(k=-1.0, zeta=0.01, omega=2 * math.pi * 54):
    return pl.ModalModel(k=(k,), zeta=(zeta,), omega=(omega,))


def test_defaults_are_the_paper():
    m = pl.ModalModel()
    assert m.m == 4e-4 and m.k == (-1.0,) and m.zeta == (0.01,)
    assert m.omega == (2 * math.pi * 54,)


def test_rigid_step_closed_form():
    model = pl.ModalModel(k=(), zeta=(), omega=())
    sim = pl.PlantSimulator(model, TS, substeps=20)
    u = 0.3
    fine = np.concatenate([sim.step(u).copy() for _ in range(50)])
    t = np.arange(fine.size) * sim.h
    np.testing.assert_allclose(fine, u * t ** 2 / (2 * model.m),
                               rtol=1e-12, atol=1e-15)


def test_flexible_step_closed_form():
    """Step of one mode alone (the rigid body subtracted)."""
    model = one_mode()
    m, k, z, w = model.m, -1.0, 0.01, model.omega[0]
    sim = pl.PlantSimulator(model, TS)
    u = 0.2
    fine = np.concatenate([sim.step(u).copy() for _ in range(200)])
    t = np.arange(fine.size) * sim.h
    rigid = u * t ** 2 / (2 * m)
    wd = w * math.sqrt(1 - z * z)
    flex = k * u / (m * w * w) * (1 - np.exp(-z * w * t) * (
        np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t)))
    np.testing.assert_allclose(fine - rigid, flex, rtol=0,
                               atol=1e-10 * np.max(np.abs(flex)))


def test_impulse_closed_form():
    """An impulse of area I sets y_rb' = I/m and q_i' = k_i I/m."""
    model = one_mode()
    m, z, w = model.m, 0.01, model.omega[0]
    imp = 1e-4
    x0 = np.array([0.0, imp / m, 0.0, -imp / m])
    sim = pl.PlantSimulator(model, TS, x0=x0)
    fine = np.concatenate([sim.step(0.0).copy() for _ in range(100)])
    t = np.arange(fine.size) * sim.h
    wd = w * math.sqrt(1 - z * z)
    expect = imp / m * t - imp / (m * wd) * np.exp(-z * w * t) * np.sin(
        wd * t)
    np.testing.assert_allclose(fine, expect, rtol=0,
                               atol=1e-11 * np.max(np.abs(expect)))


def test_transfer_function_matches_modal_sum():
    model = pl.ModalModel(m=2e-3, k=(-1.0, 1.0, -1.0), zeta=(0.01, 0.02,
                                                             0.05),
                          omega=(300.0, 900.0, 2000.0), viscous=0.01)
    w = np.array([1.0, 50.0, 300.0, 1234.0])
    num, den = model.transfer_function()
    g = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    np.testing.assert_allclose(g, pl.frequency_response(model, w),
                               rtol=1e-10)
    a, b, c = model.state_space()
    gs = [c @ np.linalg.solve(1j * wi * np.eye(a.shape[0]) - a, b)
          for wi in w]
    np.testing.assert_allclose(gs, pl.frequency_response(model, w),
                               rtol=1e-10)


@pytest.mark.parametrize('hz', [5.0, 30.0, 54.0, 80.0])
def test_simulated_sinusoid_matches_gc(hz):
    """
    Drive the simulator with a finely held sinusoid; fit gain and phase.

    With Ts = 20 us the ZOH is a delay of Ts/2 with a sinc gain, known in
    closed form, so the fit must equal G_c(jw) times that ZOH factor.
    """
    model = one_mode()
    ts = 2e-5
    w = 2 * math.pi * hz
    sim = pl.PlantSimulator(model, ts, substeps=1)
    n = int(round(4.0 / ts))
    u = np.sin(w * np.arange(n) * ts)
    y = np.empty(n)
    for i in range(n):
        y[i] = sim.step(u[i])[0]
    t = np.arange(n) * ts
    tail = t > 2.5     # zeta = 0.01: transients decay within ~1.5 s
    basis = np.stack([np.sin(w * t), np.cos(w * t), np.ones_like(t), t],
                     axis=1)[tail]
    coef, *_ = np.linalg.lstsq(basis, y[tail], rcond=None)
    measured = coef[0] + 1j * coef[1]   # y = Im(G e^{jwt}), u = sin
    # u[k] held on [k ts, (k+1) ts): response to the fundamental
    # = G(jw) * sinc * e^{-jw ts/2}; y is sampled at k ts.
    zoh_factor = (1 - np.exp(-1j * w * ts)) / (1j * w * ts)
    expect = pl.frequency_response(model, w) * zoh_factor
    assert abs(measured - expect) <= 2e-3 * abs(expect), (measured, expect)


def test_discrete_response_matches_simulator():
    model = one_mode()
    sim = pl.PlantSimulator(model, TS)
    n = 4096
    y = np.empty(n)
    sim.step(1.0)
    y[0] = sim.y
    for i in range(1, n):
        sim.step(0.0)
        y[i] = sim.y
    # Pulse response h[k] (k >= 1) -> G_d(z) = sum h[k] z^-k ; the rigid
    # body makes it grow linearly, so compare at a frequency via the
    # state-space formula instead: check a few Markov parameters.
    phi, gam, c = pl.discretize(model, TS)
    x = gam.copy()
    for i in range(6):
        assert abs(c @ x - y[i]) <= 1e-12 * max(abs(y[i]), 1e-30)
        x = phi @ x
    w = np.array([10.0, 300.0])
    gd = pl.frequency_response_d(model, TS, w)
    direct = [c @ np.linalg.solve(np.exp(1j * wi * TS) * np.eye(4) - phi,
                                  gam) for wi in w]
    np.testing.assert_allclose(gd, direct, rtol=1e-12)


def test_substep_count_does_not_matter():
    model = one_mode()
    rng = np.random.default_rng(3)
    u = rng.normal(size=80) * 0.1
    runs = {}
    for sub in (1, 20, 200):
        sim = pl.PlantSimulator(model, TS, substeps=sub)
        runs[sub] = np.concatenate([sim.step(uk).copy() for uk in u])
    scale = np.max(np.abs(runs[200]))
    np.testing.assert_allclose(runs[20], runs[200][::10], rtol=0,
                               atol=1e-12 * scale)
    np.testing.assert_allclose(runs[1], runs[200][::200], rtol=0,
                               atol=1e-12 * scale)


def test_deterministic_noise_and_quantisation():
    opts = pl.PlantOptions(noise_std=1e-6, seed=7, quantization=1e-5)
    outs = []
    for _ in range(2):
        sim = pl.PlantSimulator(one_mode(), TS, options=opts)
        ys = []
        for _ in range(30):
            sim.step(0.01)
            ys.append(sim.measure())
        outs.append(ys)
    assert outs[0] == outs[1]
    q = np.array(outs[0]) / 1e-5
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)
    sim = pl.PlantSimulator(one_mode(), TS, options=pl.PlantOptions(
        noise_std=1e-6, seed=8))
    sim.step(0.01)
    assert sim.measure() != outs[0][0]


def test_saturation_delay_and_friction_options():
    sat = pl.PlantSimulator(one_mode(), TS,
                            options=pl.PlantOptions(saturation=0.1))
    ref = pl.PlantSimulator(one_mode(), TS)
    for _ in range(10):
        sat.step(5.0)
        ref.step(0.1)
    assert sat.y == ref.y and sat.saturated == 10
    dly = pl.PlantSimulator(one_mode(), TS,
                            options=pl.PlantOptions(delay=True))
    ref.reset()
    dly.step(0.3)
    ref.step(0.0)
    dly.step(0.0)
    ref.step(0.3)
    assert dly.y == ref.y
    # Viscous friction: steady velocity u / c of the rigid mode.
    visc = pl.PlantSimulator(pl.ModalModel(k=(), zeta=(), omega=(),
                                           viscous=0.02), TS)
    for _ in range(4000):
        visc.step(0.01)
    assert abs(visc.x[1] - 0.5) < 1e-9
    # Coulomb friction: a push smaller than the friction does not move it.
    cou = pl.PlantSimulator(pl.ModalModel(k=(), zeta=(), omega=()), TS,
                            options=pl.PlantOptions(coulomb=0.05))
    cou.step(1.0)
    v = cou.x[1]
    for _ in range(50):
        cou.step(0.0)
    assert abs(cou.x[1]) < v  # decelerated by friction


def test_reset_and_propagate():
    sim = pl.PlantSimulator(one_mode(), TS)
    for _ in range(5):
        sim.step(0.1)
    y5 = sim.y
    sim.reset()
    assert sim.k == 0 and sim.y == 0.0
    sim.propagate(2.5e-3, 0.1)
    sim.propagate(2.5e-3, 0.1)
    for _ in range(4):
        sim.propagate(TS, 0.1)
    assert abs(sim.y - y5) <= 1e-12 * abs(y5)


@pytest.mark.parametrize('kwargs,name', [
    (dict(m=0.0), 'm'), (dict(m=-1.0), 'm'), (dict(m=float('nan')), 'm'),
    (dict(zeta=(-0.1,)), 'zeta'), (dict(omega=(0.0,)), 'omega'),
    (dict(k=(0.5,)), 'k'), (dict(omega=(float('inf'),)), 'omega'),
    (dict(k=(-1.0, 1.0)), 'same length'), (dict(viscous=-1.0), 'viscous'),
])
def test_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        pl.ModalModel(**kwargs)


def test_any_gain_allowed_when_asked():
    assert pl.ModalModel(k=(0.5,), allow_any_gain=True).k == (0.5,)


def test_bad_simulator_arguments():
    with pytest.raises(ValueError, match='substeps'):
        pl.PlantSimulator(one_mode(), TS, substeps=0)
    with pytest.raises(ValueError, match='ts'):
        pl.PlantSimulator(one_mode(), -1.0)
    with pytest.raises(ValueError, match='x0'):
        pl.PlantSimulator(one_mode(), TS, x0=[0.0, 1.0])
    with pytest.raises(ValueError, match='u must be finite'):
        pl.PlantSimulator(one_mode(), TS).step(float('nan'))
    with pytest.raises(ValueError, match='noise_std'):
        pl.PlantOptions(noise_std=-1.0)


def test_snap_coefficient_matches_series_of_inverse():
    """D of eq. (8) is the s^4 coefficient of the series of 1/G(s)."""
    for model in (pl.ModalModel(),
                  pl.ModalModel(m=1e-3, k=(-1.0, 1.0, -1.0),
                                zeta=(0.01, 0.02, 0.03),
                                omega=(300.0, 700.0, 1500.0))):
        num, den = model.transfer_function()
        # 1/G = den/num; series around s = 0 from the lowest powers.
        n_lo = np.trim_zeros(num[::-1], 'f')    # lowest power first
        d_lo = den[::-1]
        order = 6
        q = np.zeros(order)
        rem = np.concatenate([d_lo, np.zeros(order)])[:order].astype(float)
        for i in range(order):
            q[i] = rem[i] / n_lo[0]
            rem[i:] -= q[i] * np.concatenate(
                [n_lo, np.zeros(order)])[:order - i]
        assert abs(q[2] - model.m) <= 1e-12 * model.m
        d = ffm.snap_coefficient(model.m, model.k, model.omega)
        assert abs(q[4] - d) <= 1e-9 * abs(d), (q[4], d)
    paper = pl.ModalModel()
    assert ffm.snap_coefficient(paper.m, paper.k, paper.omega) == \
        pytest.approx(paper.m / paper.omega[0] ** 2, rel=1e-15)
