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
The planner's whole domain: random bound sets, checked independently.

Shared by ``test/test_planner_domain.py`` (a seeded subset) and
``bench/bench_planner_domain.py`` (the full sweep).  A case is a distance
``p`` and bounds ``v, a, j, d``, each log-uniform over 1e-12 .. 1e12, so
every ratio between them occurs; a quarter are quantised to a ``ts``
over the same decades.  Each plan must either

* keep every bound and end at rest at ``p`` (checked here, not with the
  planner's own checks: the exact extremes of each piece's quartic from
  its coefficients, which are what ``evaluate`` computes), and take no
  less than :func:`~ff_snap_ros.core.trajectory.duration_floor` and no
  more than the 15-segment profile; or
* be refused with a :class:`~ff_snap_ros.core.errors.ConfigurationError`,
  whose message is recorded.

Goals the same way (:func:`goal_run`): a goal from rest, then one that
preempts it at a random instant, against random bounds; each is kept
within every bound and at rest at its targets, or refused with
``GoalRejected``.

Anything else (another exception, a bound exceeded, a wrong end) is a
failure: :class:`DomainFailure` with the exact case, to reproduce it.
Where the independent LP of ``snap_lp`` can be solved, a plan must last
no more than 0.5 % longer than its certified profile (:func:`lp_gap`).

Tolerances, from float rounding
-------------------------------
A piece's start state is its predecessor's after one Horner step of at
most four terms, each bounded by (a small multiple of) the bound of the
derivative it adds to in a profile that keeps its bounds: each step adds
at most ``8 eps`` of that bound, and the rows accumulate it over the
``n`` pieces; the closed-form extremes add a few ``eps`` more.  So a
bound may read high by ``ROUNDING * n * eps`` relative, ``ROUNDING = 32``
(four times that estimate), plus the relative slack with which the
planner accepts a candidate (``trajectory._TOL``, 1e-12) or a goal
(``goals.SLACK``, 1e-9).  The end position is held to the same
allowance; the end derivatives also to the rounding the rows carry over
long segments (:func:`carried_rounding`), and goals to what the float
time base adds (:func:`time_steps`).
"""

import math
import time

import numpy as np

from ff_snap_ros.core import goals as gl
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.core.errors import ConfigurationError, GoalRejected

EPS = float(np.finfo(float).eps)
#: log10 range of the distance and of each bound.
DECADES = (-12.0, 12.0)
#: Multiple of ``n eps`` a computed peak may exceed its bound by.
ROUNDING = 32


class DomainFailure(AssertionError):
    """A case that broke the planner's contract; ``case`` reproduces it."""

    def __init__(self, kind, case, detail):
        super().__init__('%s: %s (case %r)' % (kind, detail, case))
        self.kind, self.case, self.detail = kind, case, detail


def random_case(rng):
    """
    Return ``(p, (v, a, j, d), ts)``: log-uniform magnitudes, random sign.

    ``ts`` is None (not quantised) for three cases in four, else a
    sampling time log-uniform over the same decades.
    """
    p, v, a, j, d, ts = 10.0 ** rng.uniform(*DECADES, 6)
    return (float(p) if rng.random() < 0.5 else -float(p),
            (float(v), float(a), float(j), float(d)),
            float(ts) if rng.random() < 0.25 else None)


def interval_peaks(c, h):
    """
    Exact extremes of r', r'', r''' of quartic pieces, and their end states.

    ``c`` (..., N, 5) holds ``[r, r', r'', r''', snap]`` at each piece's
    start, ``h`` (N,) the piece lengths.  Within a piece r''' is linear,
    r'' is extreme where r''' = 0 and r' where r'' = 0: those instants and
    the ends are checked.  Returns ``(low, high, end)``: the least and
    greatest r', r'', r''' over all pieces (3 each) and the state at the
    end of each piece (..., N, 4).
    """
    x0, v0, a0, j0, s = np.moveaxis(np.asarray(c, dtype=float), -1, 0)

    def at(t):
        return (x0 + t * (v0 + t * (a0 / 2 + t * (j0 / 6 + t * s / 24))),
                v0 + t * (a0 + t * (j0 / 2 + t * s / 6)),
                a0 + t * (j0 + t * s / 2), j0 + t * s)

    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        quad = s != 0
        disc = j0 * j0 - 2 * s * a0
        sq = np.sqrt(np.maximum(disc, 0.0))
        times = [np.zeros_like(s), h + 0 * s, np.where(quad, -j0 / s, -1.0),
                 np.where(quad, (-j0 + sq) / s,
                          np.where(j0 != 0, -a0 / j0, -1.0)),
                 np.where(quad, (-j0 - sq) / s, -1.0)]
    low, high = [np.inf] * 3, [-np.inf] * 3
    for t in times:
        inside = (t >= 0) & (t <= h)
        state = at(np.where(inside, t, 0.0))
        for k in range(3):
            val = np.where(inside, state[k + 1], state[k + 1] * 0)
            low[k] = min(low[k], float(np.min(val, initial=0.0)))
            high[k] = max(high[k], float(np.max(val, initial=0.0)))
    return low, high, np.stack(at(h + 0 * s), axis=-1)


def carried_rounding(c, h):
    """
    First-order bound on the rounding the rows carry to the move's end.

    Each row is its predecessor after one Horner step, which rounds each
    derivative by ``eps`` times the sum of its terms' magnitudes and
    carries the predecessor's errors along, times ``h``, ``h^2 / 2``,
    ``h^3 / 6``: over a segment far longer than the ramps (a quantised
    acceleration plateau 2000 times its ramps, whose two snap levels are
    solved to rounding) the jerk's rounding grows into the acceleration
    at the end.  Returns the absolute bounds on r', r'', r''';
    :func:`check_profile` allows ``ROUNDING`` times them at the end of
    the move (the position is held to ``tol``).  (Segments beyond 1e150
    s make them infinite: the check is then void.)
    """
    ev = ea = ej = 0.0
    for (_, v0, a0, j0, s), hh in zip(np.asarray(c).tolist(), h):
        tv = abs(v0) + hh * (abs(a0) + hh * (abs(j0) / 2 + hh * abs(s) / 6))
        ta = abs(a0) + hh * (abs(j0) + hh * abs(s) / 2)
        tj = abs(j0) + hh * abs(s)
        ev += hh * (ea + hh * ej / 2) + EPS * tv
        ea += hh * ej + EPS * ta
        ej += EPS * tj
    return ev, ea, ej


def _allowance(slack, pieces):
    """Relative allowance of a check over ``pieces`` pieces (docstring)."""
    return slack + ROUNDING * max(pieces, 1) * EPS


def check_profile(prof, p, bounds, ts=None, slack=None):
    """
    Check one planned profile (module docstring); raise DomainFailure.

    ``ts``: the profile was planned quantised to it (whole samples).
    Returns the profile's structure.
    """
    case = (p, tuple(bounds), ts)
    v, a, j, d = bounds
    tol = _allowance(tr._TOL if slack is None else slack,
                     len(prof.durations))
    if not (math.isfinite(prof.duration) and prof.duration >= 0.0):
        raise DomainFailure('duration', case, prof.duration)
    if prof.distance != p:
        raise DomainFailure('distance', case, prof.distance)
    if p == 0.0:
        return prof.structure
    if not prof.durations:
        raise DomainFailure('empty', case, prof.structure)
    low, high, ends = interval_peaks(prof._coef, np.array(prof.durations))
    peaks = [max(-lo, hi) for lo, hi in zip(low, high)]
    peaks.append(float(np.max(np.abs(prof._coef[:, 4]))))
    for name, peak, bound in zip('vajd', peaks, bounds):
        if not peak <= bound * (1 + tol):
            raise DomainFailure('bound ' + name, case, '%s peak %r, bound %r '
                                '(%.3g relative over)' % (
                                    prof.structure, peak, bound,
                                    peak / bound - 1))
    if not (low[0] if p > 0 else -high[0]) >= -tol * v:      # no reversal
        raise DomainFailure('reversal', case, (low[0], high[0]))
    end = ends[-1]
    scales = (abs(p), v, a, j)
    want = (p, 0.0, 0.0, 0.0)
    drift = (0.0,) + tuple(ROUNDING * e for e in carried_rounding(
        prof._coef, prof.durations))
    for k in range(4):
        if not abs(end[k] - want[k]) <= tol * scales[k] + drift[k]:
            raise DomainFailure('end', case, '%s: derivative %d at the end '
                                '%r, want %r' % (prof.structure, k, end[k],
                                                 want[k]))
    after = prof.evaluate(np.array([prof.duration, 2 * prof.duration]))
    if not (np.all(after[:, 0] == p) and np.all(after[:, 1:] == 0.0)):
        raise DomainFailure('hold', case, after)
    if ts is not None:
        whole = np.array(prof.durations) / ts
        if not np.all(np.abs(whole - np.round(whole)) <= 1e-9 * whole):
            raise DomainFailure('samples', case, whole)
    floor = tr.duration_floor(p, *bounds)
    longest = sum(h for _, h in tr._greedy(abs(p), *bounds, ts,
                                           ts is not None)[0])
    if not floor <= prof.duration <= longest * (1 + 1e-12):
        raise DomainFailure('duration', case, '%r not in [%r, %r]' % (
            prof.duration, floor, longest))
    return prof.structure


def plan_case(p, bounds, ts=None):
    """
    Plan one case and check it: ``('planned', structure, seconds)``.

    Or ``('refused', reason, seconds)`` for a ConfigurationError; any
    other exception, or a broken contract, raises DomainFailure.  With
    ``ts`` the plan is quantised to it.
    """
    t0 = time.perf_counter()
    try:
        prof = tr.plan(p, *bounds, ts=ts, quantize=ts is not None)
    except ConfigurationError as exc:
        return 'refused', str(exc), time.perf_counter() - t0
    except Exception as exc:          # noqa: B902 -- any other is the bug
        raise DomainFailure('exception', (p, tuple(bounds), ts),
                            '%s: %s' % (type(exc).__name__, exc)) from exc
    elapsed = time.perf_counter() - t0
    return 'planned', check_profile(prof, p, bounds, ts), elapsed


# -- goals and preemption ------------------------------------------------------

def random_goal_case(rng):
    """
    Return a goal case: bounds, a first goal from rest, a preempting one.

    Bounds as :func:`random_case`; one to three joints; target magnitudes
    log-uniform over the same decades (the second goal's mostly on the
    first's scale); the switch anywhere in the first move, at one of its
    switching instants, or after it; some joints hold (NaN), some goals
    have an earliest arrival or a second point.
    """
    n = int(rng.integers(1, 4))
    scale = 10.0 ** rng.uniform(*DECADES)
    second = scale if rng.random() < 0.7 else 10.0 ** rng.uniform(*DECADES)
    targets = second * rng.uniform(-1, 1, (1 + int(rng.random() < 0.2), n))
    targets[rng.random(targets.shape) < 0.2] = np.nan
    return dict(
        bounds=tuple(float(b) for b in 10.0 ** rng.uniform(*DECADES, 4)),
        first=scale * rng.uniform(-1, 1, (1, n)), targets=targets,
        switch=('breakpoint' if rng.random() < 0.2 else
                float(rng.uniform(0.0, 1.2))),
        earliest=(rng.uniform(0.0, 2.0, len(targets))
                  if rng.random() < 0.2 else np.zeros(len(targets))),
        pick=float(rng.random()))


def _hold(n):
    """Return the reference at rest at 0 that goals start from."""
    base = tr.MultiJointReference([tr.Sequence(0.0, [], [])
                                   for _ in range(n)])
    return gl.GoalReference(base)


def _switch_instant(case, first):
    """Return the case's switch instant in the first goal's motion [s]."""
    if case['switch'] == 'breakpoint':
        t = first.reference.breakpoints(0.0)
        return float(t[int(case['pick'] * len(t))]) if len(t) else 0.0
    return case['switch'] * first.end


def goal_run(case):
    """
    Plan the case's two goals and check the second: an outcome.

    ``('planned', method, seconds)``, or ``('rejected', reason,
    seconds)`` for a GoalRejected (of either goal); anything else raises
    DomainFailure.  The second goal keeps the last tenth before its
    switch (``keep``), as a node keeps what it may still evaluate.
    """
    bounds = case['bounds']
    t0 = time.perf_counter()
    try:
        first = gl.plan_goal(_hold(case['first'].shape[1]),
                             gl.Goal(case['first'], [0.0]), 0.0, bounds)
        t_s = _switch_instant(case, first)
        plan = gl.plan_goal(first.reference,
                            gl.Goal(case['targets'], case['earliest']),
                            t_s, bounds, keep=0.9 * t_s)
    except GoalRejected as exc:
        return 'rejected', str(exc), time.perf_counter() - t0
    except Exception as exc:          # noqa: B902 -- any other is the bug
        raise DomainFailure('exception', _printable(case), '%s: %s' % (
            type(exc).__name__, exc)) from exc
    elapsed = time.perf_counter() - t0
    check_goal(first.reference, plan, (0.9 * t_s, t_s), bounds,
               _printable(case))
    return 'planned', plan.method, elapsed


def _printable(case):
    """Return the case as plain lists (to paste into a regression test)."""
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v)
            for k, v in case.items()}


def time_steps(rates, delta):
    """
    Return what reading a reference ``delta`` off in time can add.

    Pieces start at absolute times, rounded to ``ulp(t)``, and a piece is
    searched 4 ulp late (``trajectory._nudged``): where pieces meet, a
    derivative may read its value up to ``delta = 8 ulp(t)`` away, off by
    at most ``sum_m bound_(k+m) delta^m / m!`` (``rates`` are ``(v, a, j,
    d)``; ``trajectory.check_time_base`` refuses a motion where ``delta``
    is not well below the bounds' time scales).  Returns the allowance of
    r, r', r'', r'''.
    """
    out = np.zeros(4)
    for k in range(4):
        for m in range(1, 5 - k):
            out[k] += rates[k + m - 1] * delta ** m / math.factorial(m)
    return out


def check_goal(old, plan, span, bounds, case):
    """
    Check an accepted preempting goal against the old reference.

    ``span`` is ``(keep, t_s)``: the same bits from ``keep`` to the switch
    ``t_s``; r .. r''' continuous at ``t_s``; every bound kept from ``t_s``
    on (exact extremes between the merged switching instants, from the
    states there); at rest at the targets from the last arrival on.

    Allowance: ``goals.SLACK`` plus rounding, and the time base
    (:func:`time_steps`).
    """
    keep, t_s = span
    new = plan.reference
    scale = max(float(np.max(np.abs(plan.targets))),
                float(np.max(np.abs(old.ends))))
    t = new.breakpoints(t_s)
    x = new.evaluate(t)
    tol = _allowance(gl.SLACK, x.shape[1])
    rates = np.array(bounds)
    steps = time_steps(rates, 8 * np.spacing(max(
        abs(t_s), float(np.max(np.abs(t))), plan.end)))
    limits = np.array((scale,) + tuple(rates[:3])) * tol + steps
    before = np.concatenate([np.linspace(keep, t_s, 5)[:-1],
                             old.breakpoints(keep)])
    before = before[before < t_s - 8 * np.spacing(t_s)]   # (4 ulp late)
    if not np.array_equal(old.evaluate(before), new.evaluate(before)):
        raise DomainFailure('before the switch', case, span)
    jump = np.abs(x[:, 0, :4] - old.evaluate(np.array([t_s]))[:, 0, :4])
    if not np.all(jump <= limits):
        raise DomainFailure('continuity', case, (plan.method, jump / limits))
    low, high, _ = interval_peaks(x[:, :-1, :], np.diff(t))
    peaks = [max(-lo, hi, float(np.max(np.abs(x[:, -1, k + 1]))))
             for k, (lo, hi) in enumerate(zip(low, high))]
    peaks.append(float(np.max(np.abs(x[..., 4]))))
    allowed = rates * (1 + tol) + np.append(steps[1:], 0.0)
    for name, peak, bound, top in zip('vajd', peaks, bounds, allowed):
        if not peak <= top:
            raise DomainFailure('bound ' + name, case, '%s: peak %r, bound '
                                '%r (%.3g relative over)' % (
                                    plan.method, peak, bound,
                                    peak / bound - 1))
    rest = new.evaluate(np.array([plan.end, 2 * plan.end + 1.0]))
    miss = np.abs(rest[:, :, 0] - plan.targets[-1][:, None])
    if not (np.all(miss <= tol * scale)
            and np.all(np.abs(rest[..., 1:4]) <= limits[1:])):
        raise DomainFailure('end', case, (plan.method, rest))


# -- the LP optimum ------------------------------------------------------------

#: A plan may last this much longer than the LP's certified profile.
LP_TOLERANCE = 0.005


def lp_gap(p, bounds, prof, n=80, rtol=1e-3, time_limit=2.0):
    """
    Return ``T_plan / T_lp - 1`` against the independent LP, or None.

    ``T_lp`` is the duration of the LP's profile (``snap_lp.min_time``),
    certified to keep every bound: an upper bound on the optimum.  None
    where the LP cannot be solved: HiGHS fails or is inaccurate (the
    profile integrated again from its snaps misses half the distance or
    the rest in acceleration at T/2 by more than 1e-6; a longer distance
    in that time is fine: scaled down, it keeps the bounds) or slow (an
    LP over ``time_limit`` seconds), as at bound ratios its grid cannot
    resolve.
    """
    from snap_lp import half_distance, min_time
    knee = 1.0
    if prof.structure in ('plateau', '15-segment'):
        knee = min(1.0, 1 - max(prof.durations) / prof.duration + 0.05)
    try:
        with np.errstate(all='ignore'):
            t_lp, _, lam, snaps, edges = min_time(
                abs(p), *bounds, prof.duration, n=n, knee=knee, rtol=rtol,
                bracket=(1 / 1.01, 1.001), max_n=300, full=True,
                time_limit=time_limit)
    except (ValueError, ArithmeticError, TimeoutError):
        return None
    if snaps is None or not (math.isfinite(t_lp) and t_lp > 0):
        return None
    x, acc = half_distance(snaps, edges)
    if not (2 * x >= abs(p) * (1 - 1e-6)
            and abs(acc) <= 1e-6 * bounds[1]):
        return None
    return prof.duration / t_lp - 1
