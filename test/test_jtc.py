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


"""The JTC point spacing and the offline model of JTC's sampling rules."""

from ff_snap_ros.core import experiment, jtc, loop
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.core.errors import ConfigurationError
import numpy as np
import pytest

TS_NS = 5_000_000
MS = 1_000_000
EPS_NS = 1000


def pt(p, v=None, a=None, e=None):
    def arr(x):
        return None if x is None else np.atleast_1d(np.asarray(x, float))
    return jtc.Point(arr(p), arr(v), arr(a), arr(e))


def reference(samples, quantize=False):
    """Plan a two-joint move whose snap switches fall inside periods."""
    ref = tr.plan_joints(2, [0.05, -0.03], 0.5, 20.0, 1700.0, 3.1e5,
                         scale=[1.0, 2.0], dwell=0.02, delay=0.01,
                         ts=0.005, quantize=quantize)
    return ref, np.transpose(ref.evaluate(np.arange(samples) * 0.005),
                             (1, 0, 2))


def test_effort_is_linear_and_positions_follow_the_fields():
    # Effort: linear between the points (T:296-313).
    out = jtc.interpolate(0, pt(0.0, e=1.0), 4 * MS, pt(1.0, e=3.0), MS)
    assert out.effort[0] == pytest.approx(1.5)
    # Positions only: linear, constant velocity (T:315-333).
    assert out.positions[0] == pytest.approx(0.25)
    assert out.velocities[0] == pytest.approx(250.0)
    # Quintic (T:365-406) reproduces a quintic polynomial exactly.
    c = np.array([0.3, -1.0, 2.0, 40.0, -300.0, 900.0])
    def q(t, d=0):                       # noqa: E306
        p = np.polynomial.Polynomial(c).deriv(d)
        return p(t)
    t1 = 0.2
    a = pt(q(0), q(0, 1), q(0, 2), 0.0)
    b = pt(q(t1), q(t1, 1), q(t1, 2), 0.0)
    for t in (0.0, 0.05, 0.13, 0.2):
        out = jtc.interpolate(0, a, int(t1 * 1e9), b, int(t * 1e9))
        assert out.positions[0] == pytest.approx(q(t), rel=1e-12)
        assert out.velocities[0] == pytest.approx(q(t, 1), rel=1e-10)
        assert out.accelerations[0] == pytest.approx(q(t, 2), rel=1e-9)
    # Cubic with velocities only (T:334-364).
    out = jtc.interpolate(0, pt(0.0, 0.0), 2 * MS, pt(1.0, 0.0), MS)
    assert out.positions[0] == pytest.approx(0.5)
    # A time outside the segment is clamped, without derivative terms.
    out = jtc.interpolate(0, a, int(t1 * 1e9), b, int(0.3 * 1e9))
    assert out.positions[0] == pytest.approx(q(t1), rel=1e-12)
    assert out.effort[0] == 0.0


def test_sample_before_inside_and_after_the_points():
    traj = jtc.Trajectory(
        10 * MS, np.array([0, 2 * MS, 4 * MS]), np.array([[0.], [1.], [2.]]),
        None, None, np.array([[1.], [2.], [5.]]))
    before = pt(-1.0, e=-3.0)
    # Before the state's time: no sample (T:137-140).
    assert jtc.sample(traj, 10 * MS, 8 * MS, before, 7 * MS)[0] is None
    # Before the first point: from the state before it (T:148-169).
    got, seg = jtc.sample(traj, 10 * MS, 8 * MS, before, 9 * MS)
    assert seg == -1 and got.effort[0] == pytest.approx(-1.0)
    got, _ = jtc.sample(traj, 10 * MS, 8 * MS, before, 9 * MS, 'none')
    assert got.effort[0] == -3.0
    # Inside a segment: linear, or the next point with 'none'.
    got, seg = jtc.sample(traj, 10 * MS, 8 * MS, before, 13 * MS)
    assert seg == 1 and got.effort[0] == pytest.approx(3.5)
    got, _ = jtc.sample(traj, 10 * MS, 8 * MS, before, 13 * MS, 'none')
    assert got.effort[0] == 5.0
    # After the last point: the last point, held; empty fields zero.
    for t in (14 * MS, 100 * MS):
        got, seg = jtc.sample(traj, 10 * MS, 8 * MS, before, t)
        assert seg == 2 and got.effort[0] == 5.0
        assert got.positions[0] == 2.0 and got.velocities[0] == 0.0


def test_zoh_points_hold_u_and_carry_the_exact_reference():
    ref, x = reference(61)
    u = np.random.default_rng(3).standard_normal((60, 2))
    traj = jtc.zoh_points(x, u, TS_NS, EPS_NS)
    assert len(traj) == 120
    np.testing.assert_array_equal(traj.times_ns[0::2], np.arange(60) * TS_NS)
    np.testing.assert_array_equal(traj.times_ns[1::2],
                                  np.arange(1, 61) * TS_NS - EPS_NS)
    np.testing.assert_array_equal(traj.effort[0::2], u)
    np.testing.assert_array_equal(traj.effort[1::2], u)
    want = ref.evaluate(traj.times_ns * 1e-9)          # (J, 2P, 5)
    # Exact but where a snap switch lies in the gap before a sample (here
    # the start, on the grid): then off by |jump of r''''| eps^(4-d)/(4-d)!
    jump = 2 * np.abs(x[..., 4]).max()
    eps = EPS_NS * 1e-9
    for field, d, bound in (('positions', 0, jump * eps ** 4 / 24),
                            ('velocities', 1, jump * eps ** 3 / 6),
                            ('accelerations', 2, jump * eps ** 2 / 2)):
        got = getattr(traj, field)
        scale = np.abs(want[..., d]).max()
        np.testing.assert_allclose(got, want[..., d].T, rtol=0,
                                   atol=1e-12 * scale + bound)
        np.testing.assert_allclose(got[0::2], want[:, 0::2, d].T, rtol=0,
                                   atol=1e-13 * scale)
    with pytest.raises(ConfigurationError, match='hold_end'):
        jtc.zoh_points(x, u, TS_NS, TS_NS)


def _drive(model, traj, updates):
    assert model.receive(traj, int(updates[0]))
    return np.array([model.update(t) for t in updates])


def test_two_point_spacing_gives_the_zoh_u_to_the_bit():
    _, x = reference(41)
    u = np.random.default_rng(4).standard_normal((40, 2))
    t0 = 1000 * TS_NS
    updates = t0 + np.arange(0, 39 * TS_NS, MS)
    k_of = (updates - t0) // TS_NS
    # position, effort: state_desired_ (no lead), stamp k0 Ts.
    traj = jtc.zoh_points(x, u, TS_NS, EPS_NS)
    traj.stamp_ns = t0
    got = _drive(jtc.JtcModel(2, MS, lead=False), traj, updates)
    np.testing.assert_array_equal(got, u[k_of])
    # effort only: command_next_ is one period ahead ...
    got = _drive(jtc.JtcModel(2, MS), traj, updates)
    np.testing.assert_array_equal(got, u[(updates - t0 + MS) // TS_NS])
    # ... which a stamp offset of one update period cancels.
    traj.stamp_ns = t0 + MS
    got = _drive(jtc.JtcModel(2, MS), traj, updates)
    np.testing.assert_array_equal(got, u[k_of])


def test_naive_spacing_ramps_u_from_one_sample_to_the_next():
    _, x = reference(41)
    u = np.random.default_rng(5).standard_normal((40, 2))
    t0 = 1000 * TS_NS
    updates = t0 + np.arange(0, 39 * TS_NS, MS)
    traj = jtc.naive_points(x, u, TS_NS)
    traj.stamp_ns = t0
    got = _drive(jtc.JtcModel(2, MS, lead=False), traj, updates)
    k, rest = np.divmod(updates - t0, TS_NS)
    frac = (rest / TS_NS)[:, None]
    np.testing.assert_allclose(got, u[k] + frac * (u[k + 1] - u[k]),
                               rtol=0, atol=1e-12)


def test_windows_replace_each_other_without_a_step():
    """Windowed messages, each replacing the last, give one message's u."""
    _, x = reference(81)
    u = np.random.default_rng(6).standard_normal((80, 2))
    t0 = 1000 * TS_NS
    k0 = t0 // TS_NS
    lead, window = 4, 8
    win = jtc.ZohWindow(2, TS_NS, window, EPS_NS)
    model = jtc.JtcModel(2, MS)
    got, want = [], []
    for k in range(80):
        # Reference k + lead + 1 and u_ff[k + lead] become known at k Ts.
        kk = k + lead
        if kk + 1 < 81:
            win.add_reference(k0 + kk + 1, x[kk + 1:kk + 2])
        if k == 0:
            win.add_reference(k0, x[:lead + 1])
            for i in range(lead):
                win.add_feedforward(k0 + i, u[i])
        if kk < 80:
            win.add_feedforward(k0 + kk, u[kk])
        k_first, traj = win.take()
        assert k_first == max(k0, k0 + kk - window + 1) or kk >= 80
        traj.stamp_ns = k_first * TS_NS + MS
        now = t0 + k * TS_NS + 300_000              # 0.3 ms of latency
        assert model.receive(traj, now)
        for t in range(t0 + k * TS_NS + MS, t0 + (k + 1) * TS_NS + MS, MS):
            if (t - t0) // TS_NS < 79:
                got.append(model.update(t))
                want.append(u[(t - t0) // TS_NS])
    np.testing.assert_array_equal(np.array(got), np.array(want))
    # A restart forgets the values from its sample on.
    win.forget_from(k0 + 50)
    assert win.last() == k0 + 49


def test_jtc_refuses_what_its_validation_refuses():
    _, x = reference(11)
    traj = jtc.zoh_points(x, np.ones((10, 2)), TS_NS, EPS_NS)
    traj.stamp_ns = 100 * TS_NS
    # A window ends moving: JTC's default refuses it.
    assert 'not zero' in jtc.validate(traj, 100 * TS_NS)
    assert jtc.validate(traj, 100 * TS_NS, True) is None
    assert 'ends in the past' in jtc.validate(traj, 111 * TS_NS, True)
    traj.times_ns[3] = traj.times_ns[2]
    assert 'strictly increasing' in jtc.validate(traj, 100 * TS_NS, True)


def test_fine_input_loop_equals_the_offline_loop():
    setup = experiment.paper_setup(n_joints=2)
    res = loop.run_method(setup, 'mr')
    e = jtc.run_loop_with_effort(setup, np.repeat(res.u_ff, 20, axis=1))
    np.testing.assert_allclose(e, res.e_fine, rtol=0,
                               atol=1e-12 * np.abs(res.r_fine).max())


@pytest.fixture(scope='module')
def paper():
    setup = experiment.paper_setup()
    return setup, loop.run_method(setup, 'mr')


# The rows of docs/ros2_control.md, section 7 (bench/jtc_interpolation.py):
# (rate, lead, spacing, offset, phase) -> RMS e.
@pytest.mark.parametrize('case, e_rms', [
    ((1000, True, 'naive', 0, 0), 4.22e-4),
    ((1000, True, 'naive', MS, 0), 2.81e-4),
    ((1000, True, 'zoh', 0, 0), 1.41e-4),
    ((1000, True, 'zoh', MS, 0), 3.37e-6),
    ((1000, False, 'zoh', 0, 0), 3.37e-6),
    ((1000, True, 'zoh', MS, MS // 2), 7.08e-5),
    ((200, True, 'naive', 5 * MS, 0), 3.37e-6),
])
def test_the_recorded_interpolation_errors(paper, case, e_rms):
    setup, ideal = paper
    rate, lead, spacing, offset, phase = case
    r = jtc.effort_study(setup, 10 ** 9 // rate, spacing, lead, offset,
                         phase, ideal=ideal)
    assert r['e_rms'] == pytest.approx(e_rms, rel=5e-3)
    assert r['e_ideal'] == pytest.approx(3.37e-6, rel=5e-3)
    assert r['position_max'] < 1e-13
    if r['e_rms'] < 1e-5:
        # Exact: the held effort is the ZOH u_ff on the whole fine grid.
        assert r['du_max'] == 0.0
        assert r['e_rms'] == pytest.approx(r['e_ideal'], rel=1e-9)
