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

"""
Tests of the closed-form propagation and the real-time plant (no ROS).

Accuracy is measured block by block in balanced coordinates: for the
rigid body and each mode, with rate ``r`` (``c / m`` or ``w``) and
``tau = min(dt, 1 / r)``, the velocity is scaled by ``tau``.  Then every
entry of a Phi block is O(1) at most and its error is taken absolutely
(relative to the identity it starts from), and the Gamma block's error is
relative to ``max(|Gamma|, g tau^2 / 2)``, its size (the floor keeps the
zeros of an undamped mode from dividing).  The output map ``c Gamma`` is
relative to ``|c| |Gamma|``, the condition of the sum.
"""

from decimal import Decimal, localcontext
import math

import numpy as np
import pytest

from ff_snap_ros.core import plant as pl
from ff_snap_ros.core import realtime as rt

TS = 5e-3
TS_NS = 5_000_000
DTS = (1e-9, 3.7e-8, 1e-6, 2.5e-4, 1.47e-3, 5e-3, 0.0123, 0.1, 1.0, 3.3,
       10.0)
PAPER = pl.ModalModel()
THREE = pl.ModalModel(k=(-1.0, 1.0, -1.0), zeta=(0.01, 0.05, 0.2),
                      omega=(2 * math.pi * 54, 2 * math.pi * 180,
                             2 * math.pi * 600), viscous=0.002)
MODELS = {
    'paper': PAPER,
    'paper, viscous, mass x3, frequency x0.5':
        pl.ModalModel(viscous=0.01).scaled(3.0, 0.5),
    'three modes, viscous': THREE,
    'three modes incl. zeta=1, heavy mass': pl.ModalModel(
        m=2.0, k=(-1.0, 1.0, -1.0), zeta=(0.01, 0.3, 1.0),
        omega=(300.0, 1500.0, 7000.0), viscous=0.5),
    'rigid body only': pl.ModalModel(k=(), zeta=(), omega=()),
}


def balanced_error(model, dt, phi, gam, phi_ref, gam_ref):
    """Worst block error in balanced coordinates (module docstring)."""
    rates = [model.viscous / model.m] + list(model.omega)
    gains = [1.0 / model.m] + [abs(k) / model.m for k in model.k]
    worst = 0.0
    for b, (r, g) in enumerate(zip(rates, gains)):
        tau = dt if r == 0 else min(dt, 1.0 / r)
        s = slice(2 * b, 2 * b + 2)
        d = np.array([1.0, tau])
        p, pr = (d[:, None] * m[s, s] / d for m in (phi, phi_ref))
        gb, gr = d * gam[s], d * gam_ref[s]
        worst = max(worst, np.abs(p - pr).max() / max(1.0, np.abs(pr).max()),
                    np.abs(gb - gr).max()
                    / max(g * tau * tau / 2, np.abs(gr).max()))
    c = np.zeros(model.order)
    c[0::2] = 1.0
    return max(worst, abs(c @ gam - c @ gam_ref) / (c @ np.abs(gam_ref)))


def hp_zoh(model, dt, digits=60):
    """``(Phi, Gamma)`` of the float model, in ``digits`` decimal digits."""
    a, b, _ = model.state_space()
    n = a.shape[0]
    phi, gam = np.zeros((n, n)), np.zeros(n)
    with localcontext() as ctx:
        ctx.prec = digits
        for r in range(0, n, 2):        # the blocks are independent
            m = [[Decimal(a[r, r]), Decimal(a[r, r + 1]), Decimal(b[r])],
                 [Decimal(a[r + 1, r]), Decimal(a[r + 1, r + 1]),
                  Decimal(b[r + 1])], [Decimal(0)] * 3]
            e = _dec_expm(m, Decimal(dt))
            phi[r:r + 2, r:r + 2] = [[float(e[0][0]), float(e[0][1])],
                                     [float(e[1][0]), float(e[1][1])]]
            gam[r:r + 2] = [float(e[0][2]), float(e[1][2])]
    return phi, gam


def _dec_mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)]
            for i in range(3)]


def _dec_expm(m, t):
    """Scaling and squaring with a 30-term Taylor series, in Decimal."""
    x = [[v * t for v in row] for row in m]
    norm = max(sum(abs(v) for v in row) for row in x)
    s = 0
    while norm > Decimal('0.01'):
        norm /= 2
        s += 1
    x = [[v / 2 ** s for v in row] for row in x]
    e = [[Decimal(int(i == j)) for j in range(3)] for i in range(3)]
    term = [row[:] for row in e]
    for k in range(1, 30):
        term = [[v / k for v in row] for row in _dec_mul(term, x)]
        e = [[e[i][j] + term[i][j] for j in range(3)] for i in range(3)]
    for _ in range(s):
        e = _dec_mul(e, e)
    return e


# -- closed forms --------------------------------------------------------------


@pytest.mark.parametrize('name', sorted(MODELS))
def test_closed_forms_equal_expm_to_1e12_from_1ns_to_10s(name):
    """Phi, Gamma and c Gamma equal plant.zoh (expm) to <= 1e-12."""
    model = MODELS[name]
    prop = rt.ModalPropagator(model)
    a, b, c = model.state_space()
    phi, gam = prop.transition(np.array(DTS))
    assert phi.shape == (len(DTS), 1, model.order, model.order)
    for i, dt in enumerate(DTS):
        phi_ref, gam_ref = pl.zoh(a, b, dt)
        err = balanced_error(model, dt, phi[i, 0], gam[i, 0], phi_ref,
                             gam_ref)
        assert err <= 1e-12, (dt, err)
    np.testing.assert_array_equal(prop.c, c)


@pytest.mark.parametrize('model', [
    pl.ModalModel(zeta=(0.0,)),
    pl.ModalModel(zeta=(1.0,), viscous=1e3),
    pl.ModalModel(k=(1.0,), zeta=(0.999,), omega=(2e4,), viscous=1e-6)],
    ids=['undamped', 'critical, heavy friction', 'zeta 0.999, 20 krad/s'])
def test_closed_forms_equal_60_digit_reference_to_1e12(model):
    """
    Where expm itself is off (up to 1.1e-11), a 60-digit reference decides.

    An undamped mode at 10 s (w dt = 3393), a heavily damped rigid body
    and a fast, nearly critical mode are hard for scaling and squaring;
    the closed forms stay within 1e-12 of the exact exponential of the
    same float matrices (measured: 8e-14, 3e-16, 3e-16; the floor is the
    rounding of w dt itself, about 1e-16 w dt).
    """
    prop = rt.ModalPropagator(model)
    dts = (1e-9, 1e-6, 1.47e-3, 0.1, 1.0, 10.0)
    phi, gam = prop.transition(np.array(dts))
    for i, dt in enumerate(dts):
        phi_ref, gam_ref = hp_zoh(model, dt)
        err = balanced_error(model, dt, phi[i, 0], gam[i, 0], phi_ref,
                             gam_ref)
        assert err <= 1e-12, (dt, err)


def test_small_dt_entries_elementwise_to_1e12():
    """Below 1 ms every nonzero entry is right to 1e-12 of itself."""
    model = MODELS['three modes, viscous']
    prop = rt.ModalPropagator(model)
    a, b, _ = model.state_space()
    for dt in (1e-9, 1e-7, 1e-5, 1e-3):
        phi, gam = prop.transition(dt)
        phi_ref, gam_ref = pl.zoh(a, b, dt)
        nz = phi_ref != 0
        np.testing.assert_allclose(phi[0][nz], phi_ref[nz], rtol=1e-12)
        np.testing.assert_allclose(gam[0], gam_ref, rtol=1e-12)


def test_zero_dt_is_identity():
    """Phi(0) = I and Gamma(0) = 0 exactly."""
    prop = rt.ModalPropagator(MODELS['paper, viscous, mass x3, frequency '
                                     'x0.5'])
    phi, gam = prop.transition(0.0)
    np.testing.assert_array_equal(phi[0], np.eye(4))
    np.testing.assert_array_equal(gam[0], np.zeros(4))


def test_vectorised_over_dt_and_joints_equals_one_at_a_time():
    """J joints, D intervals at once equal J x D single calls (to 1e-15)."""
    plants = pl.joint_plants(THREE, 3, TS, 20, mass_scale=(1, 2.5, 0.4),
                             frequency_scale=(1, 0.7, 1.6))
    models = [s.model for s in plants.sims]
    prop = rt.ModalPropagator(models)
    rng = np.random.default_rng(1)
    x = rng.standard_normal((3, prop.order))
    u = rng.standard_normal(3)
    dts = np.array([0.0, 1e-9, 2.5e-4, 1.3e-3, 5e-3, 2.0])
    xs = prop.propagate(x, dts, u)
    ys = prop.output(x, dts, u)
    assert xs.shape == (6, 3, prop.order) and ys.shape == (6, 3)
    for j, md in enumerate(models):
        one = rt.ModalPropagator(md)
        for i, dt in enumerate(dts):
            xj = one.propagate(x[j:j + 1], dt, u[j:j + 1])[0]
            np.testing.assert_allclose(xs[i, j], xj, rtol=1e-15, atol=0)
            a, b, c = md.state_space()
            phi, gam = pl.zoh(a, b, dt)
            ref = c @ (phi @ x[j] + gam * u[j])
            assert abs(ys[i, j] - ref) <= 1e-12 * (
                np.abs(c) @ (np.abs(phi) @ np.abs(x[j])
                             + np.abs(gam * u[j])))


def test_propagator_refuses_what_it_cannot_do():
    """Overdamped modes, mixed mode counts, negative dt: ValueError."""
    with pytest.raises(ValueError, match='zeta'):
        rt.ModalPropagator(pl.ModalModel(zeta=(1.5,)))
    with pytest.raises(ValueError, match='models'):
        rt.ModalPropagator([PAPER, THREE])
    prop = rt.ModalPropagator(PAPER)
    with pytest.raises(ValueError, match='dt'):
        prop.propagate(np.zeros((1, 4)), -1e-3, [0.0])
    with pytest.raises(ValueError, match='^x'):
        prop.propagate(np.zeros(4), 1e-3, [0.0])


# -- the real-time plant ------------------------------------------------------


def move_input(samples, joints):
    """Return a smooth move-like force [N], shape (samples, joints)."""
    k = np.arange(samples)[:, None]
    j = np.arange(joints)[None, :]
    return (0.8 * (j + 1) * np.sin(2 * math.pi * k / 120)
            * np.exp(-((k - samples / 2) / (samples / 5)) ** 2))


def make_plants(joints=3, **opts):
    return pl.joint_plants(
        THREE, joints, TS, 20, pl.PlantOptions(**opts),
        mass_scale=(1.0, 2.0, 0.5)[:joints],
        frequency_scale=(1.0, 1.3, 0.8)[:joints],
        initial_position=(0.0, 0.1, -0.2)[:joints])


def test_on_grid_inputs_equal_lockstep_to_1e12():
    """
    Inputs at k Ts: fine grid and y[k] equal JointPlants.step to 1e-12.

    Three joints with different mass and frequency scales, saturation,
    quantisation and seeded noise, 300 samples of a smooth move.
    """
    opts = dict(saturation=1.5, quantization=1e-7, noise_std=1e-6, seed=4)
    lock, plant = make_plants(**opts), rt.RealtimePlant(make_plants(**opts),
                                                        capacity=4)
    u = move_input(300, 3)
    fine_l, meas_l, fine_r, meas_r = [], [], {}, []
    for k in range(300):
        meas_l.append(lock.measure())
        fine_l.append(lock.step(u[k]).T.copy())
        meas_r.append(plant.sample(k)[1])
        assert plant.input(k * TS_NS, u[k]) == k * TS_NS
        fine_r.update(plant.completed())
    plant.advance(300 * TS_NS)
    fine_r.update(plant.completed())
    assert sorted(fine_r) == list(range(300))
    fine_l = np.array(fine_l)
    fine_r = np.array([fine_r[k] for k in range(300)])
    assert np.abs(fine_r - fine_l).max() <= 1e-12 * np.abs(fine_l).max()
    np.testing.assert_allclose(meas_r, meas_l, rtol=1e-12, atol=1e-18)
    assert [s.saturated for s in plant.plants.sims] == [
        s.saturated for s in lock.sims]
    assert sum(s.saturated for s in lock.sims) > 0
    c = plant.counters
    assert (c.inputs, c.late_inputs, c.periods_completed,
            c.periods_published, c.periods_dropped, c.samples) == (
        300, 0, 300, 300, 0, 300)


def piecewise_reference(plants, events, t_end_ns, h_ns):
    """Fine outputs on [0, t_end) by expm between events, per joint."""
    sims = plants.sims
    x = np.array([s.x for s in sims])
    u = np.zeros(len(sims))
    t = 0
    grid = {}
    for t_ev, u_ev in list(events) + [(t_end_ns, None)]:
        g = -(-t // h_ns) * h_ns
        while g < t_ev:
            for j, s in enumerate(sims):
                a, b, c = s.model.state_space()
                phi, gam = pl.zoh(a, b, (g - t) / 1e9)
                grid.setdefault(g, [0.0] * len(sims))[j] = c @ (
                    phi @ x[j] + gam * u[j])
            g += h_ns
        for j, s in enumerate(sims):
            a, b, _ = s.model.state_space()
            phi, gam = pl.zoh(a, b, (t_ev - t) / 1e9)
            x[j] = phi @ x[j] + gam * u[j]
        t = t_ev
        if u_ev is not None:
            u = np.array(u_ev, dtype=float)
    return grid


def test_inputs_at_arbitrary_instants_equal_piecewise_expm_to_1e12():
    """Inputs at random ns instants: fine grid = piecewise expm to 1e-12."""
    rng = np.random.default_rng(7)
    plant = rt.RealtimePlant(make_plants(2))
    times = np.sort(rng.integers(0, 24 * TS_NS, 36))
    times[0] = 0
    events = [(int(t), rng.uniform(-0.5, 0.5, 2)) for t in times]
    got = {}
    for t, u in events:
        plant.input(t, u)
        got.update(plant.completed())
    plant.advance(24 * TS_NS)
    got.update(plant.completed())
    assert sorted(got) == list(range(24))
    ref = piecewise_reference(make_plants(2), events, 24 * TS_NS,
                              plant.h_ns)
    ref = np.array([ref[g] for g in sorted(ref)]).reshape(24, 20, 2)
    mine = np.array([got[k] for k in range(24)])
    assert np.abs(mine - ref).max() <= 1e-12 * np.abs(ref).max()
    assert plant.counters.max_input_phase_ns > 0


def test_true_state_is_output_rate_and_held_input_at_k_ts():
    """true_state(k): y, y' (= C A x) and the input held at k Ts, exact."""
    plants = make_plants(2, saturation=0.4)
    plant = rt.RealtimePlant(make_plants(2, saturation=0.4))
    rng = np.random.default_rng(3)
    # Inputs at random instants, one exactly on k Ts (it counts from
    # there), one just after k Ts (it must not), some beyond saturation.
    times = sorted({0, 3 * TS_NS, 5 * TS_NS + 7, *rng.integers(
        1, 12 * TS_NS, 14).tolist()})
    events = [(int(t), rng.uniform(-0.6, 0.6, 2)) for t in times]
    x = np.array([s.x for s in plants.sims])
    u, t, expect = np.zeros(2), 0, {}
    for t_ev, u_ev in events + [(12 * TS_NS + 1, None)]:
        for k in range(-(-t // TS_NS), 12):
            if k * TS_NS >= t_ev:
                break
            row = []
            for j, s in enumerate(plants.sims):
                a, b, c = s.model.state_space()
                phi, gam = pl.zoh(a, b, (k * TS_NS - t) / 1e9)
                xk = phi @ x[j] + gam * u[j]
                row.append((c @ xk, c @ a @ xk, u[j]))
            expect[k] = np.array(row).T
        for j, s in enumerate(plants.sims):
            a, b, _ = s.model.state_space()
            phi, gam = pl.zoh(a, b, (t_ev - t) / 1e9)
            x[j] = phi @ x[j] + gam * u[j]
        t = t_ev
        if u_ev is not None:
            u = np.clip(u_ev, -0.4, 0.4)
    got = {}
    for t_ev, u_ev in events:
        while (max(got, default=-1) + 1) * TS_NS < t_ev:
            k = max(got, default=-1) + 1    # sample k after a later input
            got[k] = np.array(plant.true_state(k))
        plant.input(t_ev, u_ev)
    for k in range(max(got) + 1, 12):
        got[k] = np.array(plant.true_state(k))
    assert sorted(got) == sorted(expect) == list(range(12))
    for k in range(12):
        scale = np.abs(expect[k]).max(axis=1, keepdims=True) + 1e-300
        assert np.all(np.abs(got[k] - expect[k]) <= 1e-12 * scale), k
    on_grid = dict(events)[3 * TS_NS]
    np.testing.assert_array_equal(got[3][2], np.clip(on_grid, -0.4, 0.4))
    np.testing.assert_array_equal(got[5][2], expect[5][2])
    assert np.abs(got[11][1]).max() > 0
    late = rt.RealtimePlant(make_plants(2))
    late.input(TS_NS // 2, [0.3, 0.3])            # started mid-period 0
    pos, vel, eff = late.true_state(0)             # before the start
    assert (pos.tolist(), vel.tolist(), eff.tolist()) == (
        [0.0, 0.1], [0.0, 0.0], [0.0, 0.0])


def test_late_input_is_counted_and_time_never_goes_back():
    """An input stamped before the state time is applied from it."""
    plant = rt.RealtimePlant(make_plants(1))
    plant.input(0, [0.2])
    plant.advance(3 * TS_NS + 1000)
    x = plant.x.copy()
    assert plant.input(3 * TS_NS, [0.5]) == 3 * TS_NS + 1000
    assert plant.t_ns == 3 * TS_NS + 1000
    np.testing.assert_array_equal(plant.x, x)      # not moved back
    assert plant.u[0] == 0.5
    assert plant.advance(TS_NS) == 0 and plant.t_ns == 3 * TS_NS + 1000
    c = plant.counters
    assert (c.late_inputs, c.max_late_ns, c.inputs) == (1, 1000, 2)


def test_sample_after_a_later_input_is_the_output_at_k_ts():
    """y[k] is the output at k Ts even if an input moved the state past."""
    plant, lock = rt.RealtimePlant(make_plants(1)), make_plants(1)
    plant.input(0, [0.3])
    y0 = lock.sims[0].y
    lock.step(0.3)
    plant.input(TS_NS + 12345, [-0.1])            # before the tick for k=1
    y_true, _ = plant.sample(1)
    np.testing.assert_allclose(y_true, [lock.sims[0].y], rtol=1e-12)
    assert plant.sample(2)[0].shape == (1,)
    assert y0 == 0.0
    with pytest.raises(ValueError, match='^k'):
        plant.sample(2)                           # measured already


def test_tick_ignores_jitter_and_counts_missed_samples():
    """A second tick in one period is ignored; a gap is counted."""
    plant = rt.RealtimePlant(make_plants(1))
    assert plant.tick(0)[0] == 0
    assert plant.tick(TS_NS + 10)[0] == 1
    assert plant.tick(TS_NS + 4_000_000) is None
    assert plant.tick(4 * TS_NS + 7)[0] == 4
    c = plant.counters
    assert (c.samples, c.ticks_ignored, c.samples_missed) == (3, 1, 2)
    assert c.periods_without_input == 4          # periods 0 ... 3


def test_memory_is_bounded_over_a_long_run():
    """Buffers keep their size and identity; unread periods are dropped."""
    plant = rt.RealtimePlant(make_plants(3), capacity=4)
    buffers = [plant._values, plant._period, plant._fill, plant._dt,
               plant._dt_ns, plant.x, plant.u, plant._rate0, plant._u0]
    shapes = [b.shape for b in buffers]
    u = move_input(2000, 3)
    plant.start(0)
    for k in range(2000):
        plant.input(k * TS_NS + 1000, u[k])
        if k % 3 == 0:
            plant.completed()
    plant.advance(2000 * TS_NS)
    assert [b.shape for b in buffers] == shapes
    assert all(a is b for a, b in zip(buffers, [
        plant._values, plant._period, plant._fill, plant._dt, plant._dt_ns,
        plant.x, plant.u, plant._rate0, plant._u0]))
    c = plant.counters
    assert len(vars(plant)) == len(vars(rt.RealtimePlant(make_plants(3))))
    pending = len(plant.completed())
    assert c.periods_completed == 2000
    assert c.periods_published + c.periods_dropped == 2000
    assert pending == 2 and c.periods_dropped == 0    # 1998, 1999


def test_unread_periods_beyond_the_ring_are_dropped_and_counted():
    """Never reading: only the last `capacity` periods are handed out."""
    plant = rt.RealtimePlant(make_plants(1), capacity=3)
    for k in range(10):
        plant.input(k * TS_NS, [0.1])
    plant.advance(10 * TS_NS)
    out = plant.completed()
    assert [k for k, _ in out] == [7, 8, 9]
    c = plant.counters
    assert (c.periods_completed, c.periods_published, c.periods_dropped) == (
        10, 3, 7)


def test_a_long_gap_skips_periods_but_the_state_stays_exact():
    """One advance over 1000 periods: bounded work, exact final state."""
    plant, lock = rt.RealtimePlant(make_plants(1), capacity=4), make_plants(1)
    plant.input(0, [0.05])
    plant.advance(1000 * TS_NS)
    for _ in range(1000):
        fine = lock.step(0.05).copy()
    out = plant.completed()
    assert [k for k, _ in out] == [996, 997, 998, 999]
    np.testing.assert_allclose(out[-1][1][:, 0], fine[0], rtol=1e-12)
    np.testing.assert_allclose(plant.x[0], lock.sims[0].x, rtol=1e-12,
                               atol=1e-12 * np.abs(lock.sims[0].x).max())
    assert plant.counters.periods_skipped == 996


def test_start_mid_period_drops_the_partial_first_period():
    """The period the plant starts in is never handed out."""
    plant = rt.RealtimePlant(make_plants(1))
    plant.input(TS_NS // 2, [0.1])
    plant.advance(3 * TS_NS)
    assert [k for k, _ in plant.completed()] == [1, 2]
    assert plant.counters.periods_partial == 1
    assert plant.true_sample(0).tolist() == [0.0]   # before the start


def test_reset_returns_to_rest_with_fresh_noise():
    """reset(): initial state, not started, counters zero, same noise."""
    plant = rt.RealtimePlant(make_plants(2, noise_std=1e-3, seed=9))
    first = [plant.tick(k * TS_NS)[1] for k in range(3)]
    plant.input(3 * TS_NS, [1.0, 1.0])
    plant.reset()
    assert not plant.started and plant.counters.inputs == 0
    np.testing.assert_array_equal(plant.outputs(), [0.0, 0.1])
    again = [plant.tick(k * TS_NS)[1] for k in range(3)]
    np.testing.assert_array_equal(first, again)


def test_realtime_plant_refuses_bad_arguments():
    """Lockstep-only options and bad values raise ValueError naming them."""
    with pytest.raises(ValueError, match='options.coulomb'):
        rt.RealtimePlant(make_plants(1, coulomb=0.01))
    with pytest.raises(ValueError, match='options.delay'):
        rt.RealtimePlant(make_plants(1, delay=True))
    with pytest.raises(ValueError, match='capacity'):
        rt.RealtimePlant(make_plants(1), capacity=1)
    with pytest.raises(ValueError, match='^ts'):
        rt.RealtimePlant(pl.joint_plants(PAPER, 1, 1e-3 / 3, 1))
    plant = rt.RealtimePlant(make_plants(2))
    with pytest.raises(ValueError, match='^u'):
        plant.input(0, [0.0, math.nan])
    with pytest.raises(ValueError, match='^u'):
        plant.input(0, [0.0])
    with pytest.raises(ValueError, match='t_ns'):
        plant.advance(1.5)
    with pytest.raises(ValueError, match='t_ns'):
        plant.input(True, [0.0, 0.0])
