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
Runtime goals (core.goals): preemption is C^3, keeps every bound, ends exactly.

Bounds are checked densely (2e5 instants, not only the samples), and the
exact check the planner uses is compared with that dense one.
"""

from ff_snap_ros.core import goals as gl
from ff_snap_ros.core import paper
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.core.errors import GoalRejected
import numpy as np
import pytest

B = tuple(paper.MOVE[k] for k in 'vajd')
DENSE = 200001


def hold(n_joints, start=0.0):
    return gl.GoalReference(tr.plan_joints(n_joints, [0.0], *B,
                                           start=[start] * n_joints))


def goal(*targets, earliest=None):
    tg = np.array(targets, dtype=float)
    return gl.Goal(tg, np.zeros(len(tg)) if earliest is None else earliest)


def dense_peaks(ref, t0, t1):
    t = np.linspace(t0, t1, DENSE)
    x = ref.evaluate(t)
    return np.abs(x[..., 1:5]).max(axis=(0, 1)), x


def assert_switch(old, new, t_s):
    """Before t_s the same bits; at t_s r..r''' continuous to 1e-9."""
    t = np.linspace(max(t_s - 0.2, 0.0), t_s, 2001)[:-1]
    assert np.array_equal(old.evaluate(t), new.evaluate(t))
    for dt in (0.0, 1e-9):
        a = old.evaluate(np.array([t_s - dt]))[:, 0, :4]
        b = new.evaluate(np.array([t_s + dt]))[:, 0, :4]
        # Relative 1e-9 of each derivative's bound, plus its drift over 2 dt.
        tol = 1e-9 * np.array((1.0,) + B[:3]) + 2 * dt * np.array(B)
        assert np.all(np.abs(a - b) <= tol), (dt, a, b)


def test_no_goal_is_the_base_bit_for_bit():
    base = tr.plan_joints(2, [0.05, -0.05], *B, dwell=0.3, delay=0.05)
    t = np.arange(200) * 0.005
    assert np.array_equal(gl.GoalReference(base).evaluate(t),
                          base.evaluate(t))


def test_truncated_sequence_is_a_prefix():
    seq = tr.plan_sequence([0.05, -0.05, 0.1], *B, dwell=0.1, delay=0.05)
    cut = seq.truncated(seq.move_starts[1] + 0.01)
    t = np.linspace(0, seq.move_starts[2] - 1e-6, 5001)
    assert np.array_equal(cut.evaluate(t), seq.evaluate(t))
    assert cut.end == pytest.approx(0.0, abs=1e-15)
    assert len(cut.profiles) == 2


def test_scaled_profile_is_linear_and_ends_exactly():
    prof = tr.plan(0.1, *B)
    half = tr.scaled(prof, -0.037)
    t = np.linspace(0, prof.duration * 1.1, 3001)
    assert np.allclose(half.evaluate(t), prof.evaluate(t) * (-0.37),
                       rtol=0, atol=1e-12 * 4e5)
    assert half.evaluate(np.array([prof.duration * 2]))[0, 0] == -0.037
    assert half.duration == prof.duration


@pytest.mark.parametrize('seed', range(40))
def test_stop_keeps_bounds_and_rests(seed):
    rng = np.random.default_rng(seed)
    prof = tr.plan(rng.choice([-1, 1]) * 10 ** rng.uniform(-4, 0.5), *B)
    t = rng.uniform(0, prof.duration)
    x = prof.evaluate(np.array([t]))[0]
    stop = tr.stop(x[1:4], *B)
    s = stop.evaluate(np.linspace(0, stop.duration * 1.05, 50001))
    assert np.allclose(s[0, 1:4], x[1:4], rtol=0, atol=1e-12 * 4e5)
    peaks = np.abs(s[:, 1:5]).max(axis=0)
    assert np.all(peaks[1:] <= np.array(B[1:]) * (1 + 1e-9))
    assert np.allclose(s[-1, 1:], 0.0, atol=1e-9)
    assert s[-1, 0] == pytest.approx(stop.distance, abs=1e-12)


def preempt_case(rng, n_joints):
    ref = hold(n_joints)
    first = gl.plan_goal(ref, goal(rng.uniform(-0.3, 0.3, n_joints)), 0.0, B)
    t_s = rng.uniform(0.0, first.end)
    target = rng.uniform(-0.3, 0.3, n_joints)
    if rng.random() < 0.3:                      # a subset: others hold
        target[rng.integers(n_joints)] = np.nan
    return first.reference, t_s, target


@pytest.mark.parametrize('seed', range(60))
def test_preemption_is_c3_within_bounds_and_exact(seed):
    rng = np.random.default_rng(100 + seed)
    n_joints = 1 + seed % 3
    old, t_s, target = preempt_case(rng, n_joints)
    plan = gl.plan_goal(old, goal(target), t_s, B)
    new = plan.reference
    assert_switch(old, new, t_s)
    peaks, x = dense_peaks(new, t_s, plan.end + 0.1)
    assert np.all(peaks <= np.array(B) * (1 + 1e-9)), (plan.method, peaks)
    want = np.where(np.isnan(target), old.truncated(t_s).ends, target)
    assert np.array_equal(plan.targets[0], want)
    end = new.evaluate(np.array([plan.end, plan.end + 1.0]))
    assert np.abs(end[:, :, 0] - want[:, None]).max() <= 1e-15 * (
        1 + np.abs(want).max())
    assert np.abs(end[:, :, 1:]).max() <= 1e-9


def test_exact_check_agrees_with_the_dense_one():
    rng = np.random.default_rng(7)
    for _ in range(30):
        old, t_s, target = preempt_case(rng, 2)
        target = np.nan_to_num(target)
        prof = tr.plan(np.max(np.abs(target - old.truncated(t_s).ends)) + 1e-9,
                       *B)
        layer = gl.ScaledLayer(tr.Sequence(0.0, [prof], [0.0], t_s),
                               target - old.truncated(t_s).ends)
        trial = old.truncated(t_s).with_layer(layer)
        ok, peak = gl.check_bounds(trial, t_s, B)
        dense, _ = dense_peaks(trial, t_s, trial.motion_end + 0.01)
        # The exact peaks bound the dense ones, and are reached.
        exact = np.array([peak[k] for k in 'vajd'])
        if ok:
            assert np.all(dense <= exact * (1 + 1e-9))
            assert np.all(dense >= exact * (1 - 1e-3))
        else:
            assert np.any(exact > np.array(B) * (1 + 1e-9))


def test_fast_checks_decide_as_check_bounds():
    """
    The planner's own checks decide as check_bounds on the whole sum.

    Superposed candidates are checked together (_Motion.check), the
    stop-then-move tail joint by joint on its pieces (_check_pieces, on
    plain floats for few pieces); tighter bounds make both outcomes occur.
    """
    rng = np.random.default_rng(21)
    grid = dict(ts=None, quantize=False)
    seen = set()
    for i in range(30):
        n_joints = 1 + i % 3
        old, t_s, target = preempt_case(rng, n_joints)
        old = old.truncated(t_s)
        delta = np.where(np.isnan(target), old.ends, target) - old.ends
        motion = gl._Motion(old, t_s)
        lead = tr.plan(delta[np.argmax(np.abs(delta))], *B)
        starts = [t_s] + list(motion.t[motion.t > t_s][:4])
        items = [(t_q, lead) for t_q in starts]
        x = motion.x[:, 0, :]
        stopped = x, [tr.stop(x[jj, 1:4], *B) for jj in range(n_joints)]
        move, _ = gl._stop_move(old, delta, t_s, t_s, B, grid, stopped)
        tail = gl._stop_then_move(old, t_s, stopped, move)
        for k, f in ((0, 1.0), (0, 1.6), (1, 1.3), (2, 1.2), (3, 1.0)):
            bounds = list(B)
            bounds[k] /= f
            for limits in (None, (old.ends - 0.05, old.ends + 0.25)):
                want = [gl.check_bounds(
                    old.with_layer(gl._move_layer(t_q, lead, delta)), t_q,
                    bounds, limits)[0] for t_q in starts]
                assert motion.check(items, delta, bounds, limits) == want
                assert motion.check(items[:1], delta, bounds,
                                    limits) == want[:1]
                seen.update(want)
            want = gl.check_bounds(tail, t_s, bounds)[0]
            assert gl._check_pieces(tail.tail.base, bounds) == want
            assert gl._check_pieces_small(tail.tail.base, bounds) == want
            seen.add(want)
    assert seen == {True, False}


def test_preemption_methods_and_costs():
    """The figures docs/interfaces.md quotes for a reversal mid-move."""
    ref = hold(1)
    first = gl.plan_goal(ref, goal([0.05]), 0.0, B)       # the paper's move
    assert first.end == pytest.approx(0.14)
    t_s = first.end / 2
    plan = gl.plan_goal(first.reference, goal([0.0]), t_s, B)
    assert plan.method == 'immediate'
    assert plan.end - t_s == pytest.approx(0.14)          # waiting: 0.21
    assert first.end + tr.plan(0.05, *B).duration - t_s == pytest.approx(0.21)
    assert tr.plan(0.025, *B).duration == pytest.approx(0.09)   # from rest
    # A longer move, reversed early: every joint stops, then returns.
    first = gl.plan_goal(ref, goal([0.2]), 0.0, B)
    t_s = 0.3 * first.end
    plan = gl.plan_goal(first.reference, goal([0.0]), t_s, B)
    assert plan.method == 'stop'
    assert isinstance(plan.reference, gl.Spliced)
    assert plan.end < first.end + tr.plan(0.2, *B).duration - 0.05


def test_phase_synchronised_joints_start_and_arrive_together():
    ref = hold(3)
    plan = gl.plan_goal(ref, goal([0.3, -0.01, 0.0]), 0.0, B)
    assert plan.end == pytest.approx(tr.plan(0.3, *B).duration, rel=1e-12)
    t = np.linspace(0, plan.end, 1001)
    x = plan.reference.evaluate(t)
    moving = np.abs(x[:, :, 1]) > 1e-12
    assert moving[0].any() and moving[1].any() and not moving[2].any()
    first = [np.argmax(m) for m in moving[:2]]
    last = [len(m) - 1 - np.argmax(m[::-1]) for m in moving[:2]]
    assert first[0] == first[1] and last[0] == last[1]
    assert np.allclose(x[1, :, 0], x[0, :, 0] * (-0.01 / 0.3), atol=1e-15)


def test_points_visited_in_turn_with_earliest_arrivals():
    ref = hold(2)
    plan = gl.plan_goal(ref, goal([0.1, 0.0], [0.1, 0.1], [np.nan, -0.1],
                                  earliest=[0.0, 2.0, 0.0]), 0.5, B)
    assert plan.arrivals[1] == pytest.approx(2.5)
    x = plan.reference.evaluate(np.array(plan.arrivals))
    assert np.allclose(x[:, :, 0], np.array([[0.1, 0.1, 0.1],
                                             [0.0, 0.1, -0.1]]), atol=1e-15)
    assert np.abs(x[:, :, 1:4]).max() < 1e-9     # at rest at each point
    peaks, _ = dense_peaks(plan.reference, 0.5, plan.end + 0.1)
    assert np.all(peaks <= np.array(B) * (1 + 1e-9))


@pytest.mark.parametrize('bad, why', [
    (lambda: goal([np.inf]), 'finite'),
    (lambda: gl.Goal(np.zeros((0, 1)), []), 'at least one point'),
    (lambda: gl.Goal(np.zeros((gl.MAX_POINTS + 1, 1)),
                     np.zeros(gl.MAX_POINTS + 1)), 'at most'),
    (lambda: gl.Goal(np.zeros((1, 1)), [-1.0]), '>= 0'),
])
def test_bad_goals_are_rejected(bad, why):
    with pytest.raises(GoalRejected, match=why):
        bad()


def test_limits_and_bounds_reject_and_leave_the_reference():
    ref = hold(2)
    with pytest.raises(GoalRejected, match='position limits'):
        gl.plan_goal(ref, goal([0.5, 0.0]), 0.0, B,
                     limits=([-1, -1], [0.4, 1]))
    with pytest.raises(GoalRejected, match='infeasible bounds'):
        gl.plan_goal(ref, goal([0.1, 0.0]), 0.0, (B[0], 0.0, B[2], B[3]))
    assert not ref.layers


def test_memory_stays_bounded_over_many_goals():
    rng = np.random.default_rng(3)
    ref, t = hold(2), 0.0
    for i in range(300):
        plan = gl.plan_goal(ref, goal(rng.uniform(-0.1, 0.1, 2)), t, B)
        ref = plan.reference.forget_before(t)
        t += rng.uniform(0.0, 0.3)
    assert depth(ref) <= 4


def depth(ref):
    if isinstance(ref, gl.Spliced):
        return 1 + max(depth(ref.head), depth(ref.tail))
    return 1 + len(ref.layers)


def test_replay_reproduces_the_plans():
    base = tr.plan_joints(1, [0.05], *B, delay=0.05)
    goals = [(30, goal([0.2])), (45, goal([-0.1])), (150, goal([0.0]))]
    ref, plans = gl.replay(base, goals, 0.005, B)
    again, _ = gl.replay(base, goals, 0.005, B)
    t = np.arange(400) * 0.005
    assert np.array_equal(ref.evaluate(t), again.evaluate(t))
    assert [p.switch for p in plans] == [30 * 0.005, 45 * 0.005, 150 * 0.005]


def test_tracker_states():
    tracker = gl.GoalTracker(history=3)
    plan = gl.plan_goal(hold(1), goal([0.1]), 0.0, B)
    a, b = bytes(16), bytes([1] * 16)
    tracker.accept(a, 1, plan)
    assert [r.state for r in tracker.advance(0.0)] == ['executing']
    changed = tracker.accept(b, 2, plan)
    assert [r.state for r in changed] == ['preempted', 'accepted']
    tracker.advance(plan.end)
    assert tracker.records[-1].state == 'succeeded'
    for i in range(5):
        tracker.reject(bytes([i + 2] * 16), 3, 'why')
    assert len(tracker.records) == 3
    assert not tracker.known(a)
