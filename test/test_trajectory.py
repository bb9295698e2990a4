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

import numpy as np
import pytest
from scipy.optimize import minimize

from ff_snap_ros.core import trajectory as tr

# v, a, j, d chosen so that each bound becomes active at its own distance.
BOUNDS = (0.5, 20.0, 2000.0, 4e5)
TS = 5e-3

CASES = {
    # distance: (t1 > 0, t2 > 0, t3 > 0, t4 > 0)
    'snap only (j, a, v not reached)': (1e-5, (True, False, False, False)),
    'jerk reached, a not': (5e-3, (True, True, False, False)),
    'acceleration reached, v not': (0.015, (True, True, True, False)),
    'all reached': (0.5, (True, True, True, True)),
    'negative all reached': (-0.5, (True, True, True, True)),
    'negative snap only': (-1e-5, (True, False, False, False)),
}


def dense(profile, n=200001):
    t = np.linspace(-0.01, profile.duration + 0.01, n)
    return t, profile.evaluate(t)


def min_time_search(p, v, a, j, d, seed=0):
    """
    Independent optimiser over (t1, t2, t3) of the total time.

    For given t1, t2, t3 the best snap level is the largest one the bounds
    allow, and t4 follows from the distance; if t4 would be negative the
    snap is lowered so that t4 = 0.
    """
    p = abs(p)

    def total(z):
        t1, t2, t3 = np.exp(z[0]), max(z[1], 0.0), max(z[2], 0.0)
        s = min(d, j / t1, a / (t1 * (t1 + t2)),
                v / (t1 * (t1 + t2) * (2 * t1 + t2 + t3)))
        f3 = t1 * (t1 + t2) * (2 * t1 + t2 + t3)
        t4 = p / (s * f3) - (4 * t1 + 2 * t2 + t3)
        if t4 < 0:
            t4 = 0.0
        return 8 * t1 + 4 * t2 + 2 * t3 + t4

    rng = np.random.default_rng(seed)
    best = np.inf
    scale = (p / d) ** 0.25
    for _ in range(60):
        z0 = [np.log(scale) + rng.normal(0, 1.5), abs(rng.normal(0, scale)),
              abs(rng.normal(0, 3 * scale))]
        res = minimize(total, z0, method='Nelder-Mead',
                       options={'xatol': 1e-12, 'fatol': 1e-14,
                                'maxiter': 4000})
        best = min(best, res.fun)
    return best


@pytest.mark.parametrize('name', sorted(CASES))
def test_bounds_end_and_structure(name):
    p, structure = CASES[name]
    v, a, j, d = BOUNDS
    prof = tr.plan(p, *BOUNDS)
    assert tuple(tk > 0 for tk in prof.phases) == structure, prof.phases
    t, x = dense(prof)
    tol = 1 + 1e-12
    assert np.max(np.abs(x[:, 1])) <= v * tol
    assert np.max(np.abs(x[:, 2])) <= a * tol
    assert np.max(np.abs(x[:, 3])) <= j * tol
    assert np.max(np.abs(x[:, 4])) <= d * tol
    assert abs(prof.evaluate(prof.duration)[0] - p) <= 1e-12 * abs(p)
    assert np.all(x[t < 0] == 0)
    assert np.all(x[t >= prof.duration, 0] == p)
    # Snap takes only +-d and 0.
    assert set(np.unique(np.round(x[:, 4] / d, 12))) <= {-1.0, 0.0, 1.0}
    assert np.sign(x[t > 0, 1]).min() * np.sign(p) >= 0  # no overshoot


@pytest.mark.parametrize('name', sorted(CASES))
def test_active_bounds(name):
    p, structure = CASES[name]
    prof = tr.plan(p, *BOUNDS)
    act = prof.active_bounds()
    assert act['d']
    assert act['j'] == structure[1]
    assert act['a'] == structure[2]
    assert act['v'] == structure[3]


@pytest.mark.parametrize('name', sorted(CASES))
def test_jerk_and_lower_continuous_at_switches(name):
    p, _ = CASES[name]
    prof = tr.plan(p, *BOUNDS)
    starts, _ = prof.segments()
    eps = 1e-9 * max(prof.duration, 1e-3)
    left = prof.evaluate(starts - eps)
    right = prof.evaluate(starts + eps)
    scale = np.max(np.abs(dense(prof, 20001)[1]), axis=0)
    for order in range(4):
        jump = np.max(np.abs(left[:, order] - right[:, order]))
        # Continuous up to the first-order change over 2 eps.
        assert jump <= 4 * eps * scale[order + 1] + 1e-12 * scale[order], \
            (order, jump)


@pytest.mark.parametrize('name', sorted(CASES))
def test_near_time_optimal(name):
    p, _ = CASES[name]
    prof = tr.plan(p, *BOUNDS)
    best = min_time_search(p, *BOUNDS)
    # No feasible profile is shorter by more than 1 %.
    assert prof.duration <= best * 1.01, (prof.duration, best)


def test_quantized():
    v, a, j, d = BOUNDS
    for p in [1e-5, 2e-3, 0.03, 0.5, -0.5]:
        prof = tr.plan(p, *BOUNDS, ts=TS, quantize=True)
        for tk in prof.phases:
            assert abs(tk / TS - round(tk / TS)) < 1e-9
        assert abs(prof.snap) <= d
        _, x = dense(prof)
        tol = 1 + 1e-12
        assert np.max(np.abs(x[:, 1])) <= v * tol
        assert np.max(np.abs(x[:, 2])) <= a * tol
        assert np.max(np.abs(x[:, 3])) <= j * tol
        assert abs(prof.evaluate(prof.duration)[0] - p) <= 1e-12 * abs(p)
        free = tr.plan(p, *BOUNDS)
        assert free.duration <= prof.duration <= free.duration + 15 * TS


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
    (s0, e0), (s1, _) = seq.move_intervals()[:2]
    assert s0 == 0.1 and abs(s1 - (e0 + 0.05)) < 1e-15
    # C^3 across the joins: compare both sides of each move start.
    for s, e in seq.move_intervals():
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


def test_right_continuous_at_switches_on_the_sample_grid():
    """Snap sampled exactly at a switch (k Ts) is the new segment's."""
    seq = tr.plan_sequence([0.05, -0.05], *BOUNDS, dwell=0.3, delay=0.05,
                           ts=TS, quantize=True)
    k = np.arange(int(seq.duration / TS) + 2)
    snap = seq.evaluate(k * TS)[:, 4]
    mid = seq.evaluate((k + 0.5) * TS)[:, 4]
    # Phases are whole samples, so snap is constant on [k Ts, (k+1) Ts).
    np.testing.assert_array_equal(snap, mid)
