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

"""Tests of the snap-limited planner and its exact evaluation."""

import json
import math
import re
import os

import numpy as np
import pytest
from snap_lp import min_time

from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.core.errors import ConfigurationError

# v, a, j, d chosen so that each bound becomes active at its own distance.
BOUNDS = (0.5, 20.0, 2000.0, 4e5)
TS = 5e-3
# The independent check of the planner's optimality.
ISSUE = (10.0, 400.0, 3e4, 3e6)

CASES = {
    # distance: bounds reached (v, a, j); snap is always reached
    'snap only (j, a, v not reached)': (1e-5, (False, False, False)),
    'jerk reached, a not': (5e-3, (False, False, True)),
    'acceleration reached, v not': (0.015, (False, True, True)),
    'all reached': (0.5, (True, True, True)),
    'negative all reached': (-0.5, (True, True, True)),
    'negative snap only': (-1e-5, (False, False, False)),
}


def dense(profile, n=200001):
    t = np.linspace(-0.01, profile.duration + 0.01, n)
    return t, profile.evaluate(t)


def random_case(rng):
    """Distance 1e-6..10, each bound over four decades."""
    return (10 ** rng.uniform(-6, 1),
            (10 ** rng.uniform(-1, 3), 10 ** rng.uniform(1, 5),
             10 ** rng.uniform(2, 6), 10 ** rng.uniform(4, 8)))


def check_profile(prof, p, bounds, n=200001, exact_snap=True):
    """Dense check: bounds at every instant, end exact and at rest, C^3."""
    v, a, j, d = bounds
    t, x = dense(prof, n)
    tol = 1 + 1e-12
    for k, b in zip((1, 2, 3, 4), (v, a, j, d)):
        assert np.max(np.abs(x[:, k])) <= b * tol, (k, prof.structure)
    # the exact peaks agree with (and bound) the dense samples
    peaks = prof.peaks()
    for k, name in zip((1, 2, 3), 'vaj'):
        assert np.max(np.abs(x[:, k])) <= peaks[name] * tol
        assert peaks[name] <= dict(zip('vaj', bounds))[name] * tol
    end = prof.evaluate(prof.duration)
    assert abs(end[0] - p) <= 1e-12 * abs(p)
    inside = prof.evaluate(prof.duration * (1 - 1e-15))
    scale = np.max(np.abs(x), axis=0)
    for k in (1, 2, 3):
        assert abs(inside[k]) <= 1e-9 * scale[k] + 1e-300
    assert np.all(x[t < 0] == 0)
    assert np.all(x[t >= prof.duration, 0] == p)
    assert np.all(x[t >= prof.duration, 1:] == 0)
    if exact_snap:
        assert set(np.unique(np.round(x[:, 4] / d, 12))) <= {-1.0, 0.0, 1.0}
    assert np.sign(x[t > 0, 1]).min() * np.sign(p) >= 0  # no overshoot
    # C^3: r .. r''' continuous at every switch
    starts, _ = prof.segments()
    eps = 1e-9 * prof.duration
    left = prof.evaluate(starts - eps)
    right = prof.evaluate(starts + eps)
    for order in range(4):
        jump = np.max(np.abs(left[:, order] - right[:, order]))
        assert jump <= 4 * eps * scale[order + 1] + 1e-12 * scale[order], \
            (order, jump)


@pytest.mark.parametrize('name', sorted(CASES))
def test_bounds_end_and_structure(name):
    p, reached = CASES[name]
    prof = tr.plan(p, *BOUNDS)
    check_profile(prof, p, BOUNDS)
    act = prof.active_bounds()
    assert act['d']
    assert (act['v'], act['a'], act['j']) == reached, act


def test_snap_only_is_the_chebyshev_optimum():
    """Issue 11: p = 0.001, 0.02 are limited by the snap bound only."""
    d = ISSUE[3]
    for p in (0.001, 0.02):
        prof = tr.plan(p, *ISSUE)
        T = (384 * p / d) ** 0.25
        assert prof.structure == 'free'
        assert abs(prof.duration - T) <= 1e-9 * T
        # bang-bang snap, switches at T/2 (1 - cos(k pi/4)), k = 1, 2, 3
        starts, snaps = prof.segments()
        sw = T / 2 * (1 - np.cos(np.arange(1, 4) * np.pi / 4))
        np.testing.assert_allclose(starts[1:-1], sw, rtol=1e-9)
        np.testing.assert_array_equal(snaps, [d, -d, d, -d])
        old = sum(h for _, h in tr._greedy(p, *ISSUE, None, False)[0])
        assert abs(old - (512 * p / d) ** 0.25) <= 1e-9 * old
        check_profile(prof, p, ISSUE)


def test_issue_case_p03_beats_the_15_segment_profile():
    p = 0.3
    prof = tr.plan(p, *ISSUE)
    old = sum(h for _, h in tr._greedy(p, *ISSUE, None, False)[0])
    assert prof.duration <= old * (1 - 0.05)
    best, _, _ = min_time(p, *ISSUE, prof.duration)
    assert prof.duration <= best * 1.005
    check_profile(prof, p, ISSUE)


def test_against_independent_lp():
    """
    No profile the LP finds is more than 0.5 % shorter (seeded sample).

    ``min_time`` returns the certified duration of a profile that keeps
    every bound at every instant, so it is an upper bound on the optimum;
    a coarse grid only makes it longer.  The full sweep of 1000 cases is
    ``bench/verify_planner_optimality.py``.
    """
    rng = np.random.default_rng(11)
    worst = -1.0
    for _ in range(30):
        p, bounds = random_case(rng)
        prof = tr.plan(p, *bounds)
        knee = 1.0
        if prof.structure in ('plateau', '15-segment'):
            cruise = max(prof.durations)
            knee = min(1.0, 1 - cruise / prof.duration + 0.05)
        best, _, _ = min_time(p, *bounds, prof.duration, n=80, knee=knee,
                              rtol=1e-3, bracket=(1 / 1.01, 1.001),
                              max_n=300)
        worst = max(worst, prof.duration / best - 1)
        assert prof.duration <= best * 1.005, (p, bounds, prof.structure)
    assert worst > -0.02   # the LP is not vacuous: it comes close


def test_random_profiles_dense():
    """Every bound at every instant, end exact, C^3, on random cases."""
    rng = np.random.default_rng(3)
    for _ in range(60):
        p, bounds = random_case(rng)
        p = math.copysign(p, rng.uniform(-1, 1))
        prof = tr.plan(p, *bounds)
        check_profile(prof, p, bounds, n=20001)
        old = sum(h for _, h in tr._greedy(abs(p), *bounds, None, False)[0])
        assert prof.duration <= old * (1 + 1e-12)


def test_fallback_is_always_valid():
    rng = np.random.default_rng(5)
    for _ in range(200):
        p, bounds = random_case(rng)
        segs, _ = tr._greedy(p, *bounds, None, False)
        assert tr._valid(tr._clean(segs), p, *bounds)


def test_quantized():
    v, a, j, d = BOUNDS
    rng = np.random.default_rng(7)
    cases = [(p, BOUNDS) for p in [1e-5, 1e-4, 2e-3, 0.03, 0.5, -0.5]]
    cases += [random_case(rng) for _ in range(20)]
    for p, bounds in cases:
        prof = tr.plan(p, *bounds, ts=TS, quantize=True)
        for h in prof.durations:
            assert abs(h / TS - round(h / TS)) < 1e-9
        check_profile(prof, p, bounds, n=20001, exact_snap=False)
        free = tr.plan(p, *bounds)
        old = tr._greedy(abs(p), *bounds, TS, True)[0]
        assert free.duration <= prof.duration
        assert prof.duration <= sum(h for _, h in old) + 1e-9 * TS


def test_quantized_optimal_family_is_used():
    """Short moves: the rounded Chebyshev-like profile beats 15 segments."""
    prof = tr.plan(1e-5, *BOUNDS, ts=TS, quantize=True)
    assert prof.structure == 'free'
    assert prof.duration == pytest.approx(4 * TS)
    old = tr._greedy(1e-5, *BOUNDS, TS, True)[0]
    assert sum(h for _, h in old) == pytest.approx(8 * TS)


def test_derivatives_agree_with_finite_differences():
    prof = tr.plan(0.5, *BOUNDS)
    t = np.linspace(0.0013, prof.duration - 0.0013, 997)
    for h in (1e-4, 5e-5):
        x = prof.evaluate(t)
        xp = prof.evaluate(t + h)
        xm = prof.evaluate(t - h)
        for order in range(3):   # r -> r', r' -> r'', r'' -> r'''
            fd = (xp[:, order] - xm[:, order]) / (2 * h)
            err = np.abs(fd - x[:, order + 1])
            # Away from the snap switches, central differences are O(h^2).
            starts, _ = prof.segments()
            far = np.min(np.abs(t[:, None] - starts[None]), axis=1) > 2 * h
            scale = np.max(np.abs(x[:, order + 2])) if order < 3 else 1
            assert np.max(err[far]) <= h ** 2 * np.max(
                np.abs(x[:, min(order + 3, 4)])) + 1e-9 * scale


def test_zero_distance():
    prof = tr.plan(0.0, *BOUNDS)
    assert prof.duration == 0.0
    assert np.all(prof.evaluate([-1.0, 0.0, 1.0])[:, 1:] == 0)


@pytest.mark.parametrize('name,value', [
    ('v', 0.0), ('a', -1.0), ('j', float('nan')), ('d', float('inf'))])
def test_bad_bounds(name, value):
    kwargs = dict(zip('vajd', BOUNDS))
    kwargs[name] = value
    with pytest.raises(ValueError, match='^%s must' % name):
        tr.plan(0.1, **kwargs)


@pytest.mark.parametrize('name', ['distance', 'v', 'a', 'j', 'd', 'ts'])
@pytest.mark.parametrize('value', [1e-300, 5e-324, 1e300])
def test_magnitudes_beyond_the_domain_are_refused(name, value):
    """
    The paper's move with d = 1e-300 divided by zero; now it is refused.

    Every input's magnitude must lie in DOMAIN (products of two inputs
    stay in the float range); the error names the input, and ``stop``
    refuses such bounds too.
    """
    kwargs = dict(zip('vajd', (0.5, 20.0, 2000.0, 4e5)), distance=0.05,
                  ts=TS, quantize=True)
    kwargs[name if name in kwargs else name[0]] = value
    with pytest.raises(ConfigurationError,
                       match=re.escape('no plan for %s = %r: ' % (name, value))):
        tr.plan(**kwargs)
    if name in 'vajd':
        with pytest.raises(ConfigurationError, match='no plan for %s' % name):
            tr.stop((0.1, 0.0, 0.0), **{k: kwargs[k] for k in 'vajd'})
    assert tr.plan(1e-100, 1e100, 1e-100, 1e100, 1e-100).distance == 1e-100


def test_bad_distance():
    with pytest.raises(ValueError, match='distance'):
        tr.plan(float('nan'), *BOUNDS)
    with pytest.raises(ValueError, match='ts is required'):
        tr.plan(0.1, *BOUNDS, quantize=True)


def test_sequence_back_and_forth():
    seq = tr.plan_sequence([0.1, -0.1], *BOUNDS, start=0.2, dwell=0.05,
                           delay=0.1, repeat=2)
    assert len(seq.profiles) == 4
    t = np.linspace(-0.1, seq.duration + 0.1, 100001)
    x = seq.evaluate(t)
    assert np.all(x[t < 0.1, 0] == 0.2)
    np.testing.assert_allclose(x[-1, 0], 0.2, atol=1e-15)
    ends = seq.move_starts + [p.duration for p in seq.profiles]
    assert seq.move_starts[0] == 0.1
    assert abs(seq.move_starts[1] - (ends[0] + 0.05)) < 1e-15
    # C^3 across the joins: compare both sides of each move start.
    for s, e in zip(seq.move_starts, ends):
        for tt in (s, e):
            left, right = seq.evaluate([tt - 1e-10, tt + 1e-10])
            np.testing.assert_allclose(left[:4], right[:4],
                                       atol=BOUNDS[3] * 1e-9)
    with pytest.raises(ValueError, match='repeat'):
        tr.plan_sequence([0.1], *BOUNDS, repeat=0)
    with pytest.raises(ValueError, match='dwell'):
        tr.plan_sequence([0.1], *BOUNDS, dwell=-1.0)


def test_multi_joint_independent():
    seqs = [tr.plan_sequence([0.1], *BOUNDS), tr.plan_sequence([-0.3],
                                                               *BOUNDS)]
    ref = tr.MultiJointReference(seqs)
    t = np.linspace(0, ref.duration, 101)
    x = ref.evaluate(t)
    assert x.shape == (2, 101, 5)
    np.testing.assert_array_equal(x[1], seqs[1].evaluate(t))
    assert ref.duration == max(s.duration for s in seqs)


def test_synchronized_joints():
    distances = [0.05, -0.3, 1e-4, 0.0, 0.02, -2.0]
    bounds = [BOUNDS, BOUNDS, (0.1, 5.0, 100.0, 1e4), BOUNDS, ISSUE,
              (2.0, 50.0, 5e3, 1e6)]
    alone = [tr.plan(p, *b) for p, b in zip(distances, bounds)]
    profs = tr.plan_synchronized(distances, bounds)
    T = max(prof.duration for prof in alone)
    assert all(prof.duration == T for prof in profs)
    for prof, solo, p, b in zip(profs, alone, distances, bounds):
        if p == 0.0:
            assert np.all(prof.evaluate(np.linspace(0, T, 11)) == 0)
            continue
        check_profile(prof, p, b, n=100001, exact_snap=(prof is solo))
        # r_j(t T_j / T): derivative n scales by (T_j / T)^n
        k = solo.duration / T
        t = np.linspace(0, T, 2001)
        np.testing.assert_allclose(
            prof.evaluate(t), solo.evaluate(t * k) * k ** np.arange(5),
            rtol=1e-9, atol=1e-9 * np.max(np.abs(solo.evaluate(t * k)
                                                 * k ** np.arange(5))))
    shared = tr.plan_synchronized([0.1, 0.2], BOUNDS)
    assert shared[0].duration == shared[1].duration
    with pytest.raises(ValueError, match='bounds'):
        tr.plan_synchronized([0.1, 0.2], [BOUNDS])


def test_plan_joints_synchronize():
    ref = tr.plan_joints(3, [0.05, -0.05], *BOUNDS, scale=[1.0, 0.2, -0.5],
                         start=[0.0, 1.0, 2.0], dwell=0.1, delay=0.02,
                         synchronize=True)
    starts = [s.move_starts for s in ref.sequences]
    for s in starts[1:]:
        np.testing.assert_array_equal(s, starts[0])
    durs = [[p.duration for p in s.profiles] for s in ref.sequences]
    assert durs[1] == durs[0] and durs[2] == durs[0]
    t = np.linspace(0, ref.duration, 20001)
    x = ref.evaluate(t)
    v, a, j, d = BOUNDS
    for k, b in zip((1, 2, 3, 4), BOUNDS):
        assert np.max(np.abs(x[..., k])) <= b * (1 + 1e-12)
    np.testing.assert_allclose(x[:, -1, 0], [0.0, 1.0, 2.0], atol=1e-15)
    with pytest.raises(ValueError, match='quantize'):
        tr.plan_joints(2, [0.05], *BOUNDS, ts=TS, quantize=True,
                       synchronize=True)


def test_right_continuous_at_switches_on_the_sample_grid():
    """Snap sampled exactly at a switch (k Ts) is the new segment's."""
    seq = tr.plan_sequence([0.05, -0.05], *BOUNDS, dwell=0.3, delay=0.05,
                           ts=TS, quantize=True)
    k = np.arange(int(seq.duration / TS) + 2)
    snap = seq.evaluate(k * TS)[:, 4]
    mid = seq.evaluate((k + 0.5) * TS)[:, 4]
    # Segments are whole samples, so snap is constant on [k Ts, (k+1) Ts).
    np.testing.assert_array_equal(snap, mid)


def test_touch_newton_agrees_with_nested_roots(monkeypatch):
    """The fast 'touch' solve and its safe fallback give the same move."""
    p, bounds = 0.0041, (0.291, 3.12e3, 1.28e5, 2.83e6)
    fast = tr.plan(p, *bounds)
    assert fast.structure == 'touch'
    check_profile(fast, p, bounds)
    monkeypatch.setattr(tr, '_touch_newton', lambda *args: None)
    safe = tr.plan(p, *bounds)
    assert safe.structure == 'touch'
    assert abs(safe.duration - fast.duration) <= 1e-12 * fast.duration
    np.testing.assert_allclose(safe.durations, fast.durations, rtol=1e-9)


def test_duration_floor_never_exceeds_a_plan():
    """
    duration_floor bounds every plan from below, quantised ones too.

    Goals order their preemption candidates by it before planning them,
    so a floor above a plan would reorder them.  It is the optimum where
    only the snap bound limits (p = 0.001 with the bounds above).
    """
    rng = np.random.default_rng(11)
    for i in range(1500):
        p, bounds = random_case(rng)
        p = math.copysign(p, rng.uniform(-1, 1))
        kw = dict(ts=TS, quantize=True) if i % 3 == 0 else {}
        floor = tr.duration_floor(p, *bounds)
        assert 0.0 < floor <= tr.plan(p, *bounds, **kw).duration, (p, bounds)
    assert tr.duration_floor(0.0, *BOUNDS) == 0.0
    prof = tr.plan(0.001, *ISSUE)
    assert tr.duration_floor(0.001, *ISSUE) == pytest.approx(
        prof.duration, rel=2e-6)


def test_rest_evaluation_is_the_search_bit_for_bit():
    """After every move a reference evaluates without the piece search."""
    seqs = [tr.plan_sequence([0.1, -0.03], *BOUNDS, start=-0.0, dwell=0.1),
            tr.plan_sequence([], *BOUNDS, start=0.2),
            tr.plan_sequence([0.0], *BOUNDS, delay=0.05)]
    ref = tr.MultiJointReference(seqs)
    t = np.linspace(ref.motion_end, ref.motion_end + 2.0, 401)
    for x, seq in zip(ref.evaluate(t), seqs):
        want = tr._evaluate(*seq._pieces, t)
        assert x.tobytes() == want.tobytes()
        assert seq.evaluate(t).tobytes() == want.tobytes()


def test_recorded_sweep_of_1000_cases_still_holds():
    """
    The 1000-case LP sweep, recorded, checked against today's planner.

    ``bench/verify_planner_optimality.py`` ran the independent LP on 1000
    random cases (distances 1e-6..10, each bound over four decades; 20 min
    on two cores) and recorded each case's certified LP duration.  Here the
    planner plans every case again: the same duration as recorded (so the
    record is of this planner) and never more than 0.5 % above the LP's.
    """
    path = os.path.join(os.path.dirname(__file__), '..', 'bench', 'results',
                        'planner-optimality.json')
    with open(path) as f:
        record = json.load(f)
    rows = record['rows']
    assert len(rows) >= 1000
    worst = -1.0
    for row in rows:
        prof = tr.plan(row['p'], *row['bounds'])
        assert prof.duration == pytest.approx(row['T_plan'], rel=1e-9)
        assert prof.duration <= row['T_lp'] * 1.005, row
        worst = max(worst, prof.duration / row['T_lp'] - 1)
    assert worst < 0.001
