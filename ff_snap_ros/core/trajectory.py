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
Snap-limited (4th-order) point-to-point trajectories, evaluated exactly.

A move of distance ``p`` starts and ends at rest.  Snap is piecewise
constant, so ``r(t)`` is a piecewise quartic and C^3 (jerk continuous),
and :meth:`Profile.evaluate` is exact.  :func:`plan` keeps ``|r'| <= v``,
``|r''| <= a``, ``|r'''| <= j`` and ``|r''''| <= d`` at every instant.

Time-optimal planning
---------------------
A shortest rest-to-rest move can be taken antisymmetric about ``T/2``: if
the snap ``u(t)`` is feasible so is ``-u(T - t)``, and so is their mean
(linear dynamics, convex bounds).  Only the first half is designed, with
the end conditions ``r''(T/2) = 0`` and ``r(T/2) = p/2``; the second half
is the mirror ``u(T - t) = -u(t)``.  On the half, snap is bang-bang
(Pontryagin) with zero-snap arcs where a bound is active, so the jerk is
piecewise linear: a *positive lobe* (ramp up to ``J1 <= j``, a plateau at
``j`` when reached, ramp down to 0), an acceleration plateau at ``a`` when
reached, then a *negative part* (ramp down to ``-K``, ``K <= j``, a
plateau at ``-j`` when reached, and a tail).  Both carry the same area,
the peak acceleration, which makes ``r''(T/2) = 0``.  Three families are
solved exactly (``brentq`` to full precision):

* ``'free'``, velocity bound not reached: the negative part ends at
  ``T/2`` on its ramp or on its jerk plateau.  One monotone parameter (the
  peak acceleration, then the acceleration plateau) is solved for the
  distance.  With only the snap bound active this is the Chebyshev
  pattern, switches at ``T/2 (1 - cos(k pi/4))``, ``T = (384 p/d)^(1/4)``,
  where the 15-segment profile needs ``(512 p/d)^(1/4)`` (7.5 % longer).
* ``'touch'``: the velocity reaches ``v`` at ``T/2`` only.  The negative
  part ends with a rising ramp that takes back a fraction ``rho`` of
  ``K``; for each ``rho`` the condition ``r'(T/2) = v`` fixes the peak
  acceleration, and ``rho`` is solved for the distance.
* ``'plateau'``: ``rho = 1`` (jerk and acceleration zero at the top
  speed), then a constant-velocity phase for the remaining distance.

Each candidate is checked (exact peaks of every derivative on every
segment; end at rest at ``p``) and the shortest valid one is used.  The
symmetric 15-segment profile of Lambrechts, Boerlage and Steinbuch (2005),
greedy make4-style phases ``t1..t4`` (:func:`_phases`), is always a
candidate too (``structure == '15-segment'``), so planning in the domain
(below) never fails; it wins ties (1e-12), e.g. the paper's move, and is
then bit-identical to the previous planner's profile (but at extreme
bound ratios: see Domain).

What optimal means here: a 'free' solution that keeps the velocity bound
is the optimum (for a fixed duration the largest distance is an LP; a
bound that is not active can be dropped, and within the remaining bounds
the structure above is the Pontryagin one).  With the velocity bound
active the true optimum of this problem chatters (a third-order state
constraint, Robbins 1980): snap switches accumulate where a velocity
plateau begins and ends, and near the onset of a plateau the velocity may
touch ``v`` at several instants.  Those profiles are not planned; 'touch'
and 'plateau' are finite-switch approximations of them.  The remaining
gap is measured by an independent LP over piecewise-constant snap
(``test/snap_lp.py``, ``bench/verify_planner_optimality.py``).  Recorded
sweep of 1000 random cases (``bench/results/planner-optimality.json``): the
LP never beat a 'free' or 'touch' profile beyond its own discretisation
error, and beat velocity-plateau profiles (mostly still the 15-segment
one, which ties with 'plateau') by at most 0.084 %.

Quantised mode
--------------
With ``ts`` and ``quantize=True`` every segment lasts a whole number of
samples.  For the 'free' and 'touch' families each half-segment is
rounded *up* and the positive and negative snap levels are re-solved (two
linear equations: ``r''(T/2) = 0``, ``r(T/2) = p/2``); the result is kept
only if its exact peaks keep every bound.  The 15-segment profile is
quantised as before: phases rounded up, snap level lowered to
``d' = p / f(t1..t4)``, ``f`` the distance per unit snap; because ``f``,
``f/t1``, ``f/(t1(t1+t2))`` and ``f/(t1(t1+t2)(2t1+t2+t3))`` all grow
with every phase, its peaks never exceed the unquantised ones, so it is
always valid.  The shortest valid quantised candidate is used.

Synchronised joints
-------------------
:func:`plan_synchronized` plans every joint time-optimally (``T_j``) and
stretches the faster ones to ``T = max T_j``: ``r_j(t T_j / T)``.  That is
exact (durations times ``T/T_j``, snaps times ``(T_j/T)^4``) and
derivative ``n`` scales by ``(T_j/T)^n <= 1``, so every bound still holds.

Evaluation
----------
A closed-form piecewise polynomial (a quartic per segment, Horner form),
vectorised over any array of times.  Before the start the profile is at
rest at 0; after the end it holds ``p``.  At a switching instant it is
right-continuous: the snap sampled exactly at a switch is the new
segment's (see ``_nudged``).

Domain
------
:func:`plan` and :func:`stop` take a distance (if not 0), bounds and
``ts`` whose magnitudes lie in :data:`DOMAIN` (1e-100 .. 1e100), in any
ratio; beyond, a :class:`~.errors.ConfigurationError` names the input
(products of two of them, ``a d`` or ``v / d``, would leave the float
range: ``d = 1e-300`` divided by zero).  Within it every plan keeps its
bounds and ends at rest at the distance, or is refused (a quantised plan
whose samples are so long that its snap level ``p / f`` is no normal
float): ``bench/bench_planner_domain.py`` checks 1e5 random sets over
1e-12 .. 1e12 and more over 1e-100 .. 1e100.  What extreme ratios need:
each greedy phase is cleaned against the phases it is computed from, not
the whole move; a root whose bracket spans hundreds of decades is first
narrowed by its exponent (:func:`_root`); a long cruise starts at zero
acceleration (:func:`_coefficient_rows`).

A :class:`Sequence` places its moves at absolute times, whose rounding
``ulp(t)`` (and the 4-ulp search) limits how finely the bounds' time
scales ``v/a``, ``a/j``, ``j/d`` are resolved: a derivative read where
pieces meet may be off by about ``8 ulp(t) / tau`` of its bound, ``tau``
the shortest scale (1e-9 at t = 2800 s with the paper's bounds).  A move
whose end has ``tau`` below 64 ulp is refused (:func:`check_time_base`):
its pieces would no longer be told apart.
"""

from dataclasses import dataclass, field
import functools
import itertools
import math

import numpy as np
from scipy.optimize import brentq

from .checks import integer, number, per_joint
from .errors import ConfigurationError

__all__ = ['DOMAIN', 'MultiJointReference', 'Profile', 'Sequence',
           'TIME_ULPS', 'check_time_base', 'plan',
           'plan_joints', 'plan_phase_synchronized', 'plan_sequence',
           'plan_synchronized', 'scaled', 'stop']

_SIGNS = np.array([1, 0, -1, 0, -1, 0, 1, 0, -1, 0, 1, 0, 1, 0, -1], float)
_PHASE_OF_SEGMENT = [0, 1, 0, 2, 0, 1, 0, 3, 0, 1, 0, 2, 0, 1, 0]
ORDER = 4  # derivatives returned: r, r', r'', r''', r''''
_EPS = np.finfo(float).eps
_TOL = 1e-12        # relative slack of the validity checks
_TINY = np.finfo(float).tiny   # the smallest normal float

#: Magnitudes of the distance, the bounds and ts that are planned (module
#: docstring, "Domain").
DOMAIN = (1e-100, 1e100)
#: Least number of ulp of the time a move reaches in the bounds' shortest
#: time scale (:func:`check_time_base`).
TIME_ULPS = 64


def _in_domain(name, value):
    """Return ``value`` if its magnitude lies in :data:`DOMAIN`, or raise."""
    lo, hi = DOMAIN
    if not lo <= abs(value) <= hi:
        raise ConfigurationError(
            'no plan for %s = %r: the planner takes magnitudes in [%g, %g] '
            '(beyond, its products of two of them leave the float range)'
            % (name, value, lo, hi))
    return value


def check_time_base(bounds, t):
    """
    Check that float times up to ``t`` resolve the bounds' time scales.

    A reference is evaluated at absolute times, which carry a rounding of
    ``ulp(t)`` (and the piece search is 4 ulp late, :func:`_nudged`): a
    derivative may read its value ``delta`` away, off by about ``delta``
    times the next derivative's bound.  Relative to its own bound that is
    ``delta / tau``, ``tau`` the shortest of ``v/a``, ``a/j`` and ``j/d``.
    Where ``tau`` is below ``TIME_ULPS`` ulp of ``t`` the pieces of a
    move are no longer told apart (with ``j/d`` below 1e-17 s at t = 0.1
    s, or a move that ends after 1e20 s): the reference would break its
    bounds many times over, so it is refused (ConfigurationError).
    """
    v, a, j, d = bounds
    tau, name = min((v / a, 'v/a'), (a / j, 'a/j'), (j / d, 'j/d'))
    ulp = np.spacing(abs(float(t)))
    if TIME_ULPS * ulp > tau:
        raise ConfigurationError(
            'the bounds\' time scale %s = %.3g s is below %d ulp of the '
            'time the motion reaches, t = %.3g s (%.3g s): the float time '
            'base cannot resolve it' % (name, tau, TIME_ULPS, t, ulp))


def _distance(distance):
    """Return a move's distance as a finite float, or raise."""
    try:
        p = float(distance)
    except (TypeError, ValueError):
        raise ConfigurationError('distance must be a number, got %r' % (distance,)) \
            from None
    if not math.isfinite(p):
        raise ConfigurationError('distance must be finite, got %r' % (distance,))
    return p


def _bounds(v, a, j, d):
    """Return the bounds as floats, each finite, > 0 and in :data:`DOMAIN`."""
    return tuple(_in_domain(n, number(n, x, positive=True))
                 for n, x in (('v', v), ('a', a), ('j', j), ('d', d)))


def _nudged(t):
    """
    Move times up by 4 ulp, for the segment search only.

    Switching instants are sums of phase durations and sample times are
    ``k Ts``: an instant that is a switch in exact arithmetic may land an
    ulp either side of it.  Searching with ``t + 4 ulp`` makes evaluation at
    a switch right-continuous (snap takes its new value) whatever the
    rounding; the polynomial of the new segment is then evaluated a few ulp
    before its start, which changes r, r', r'' by nothing representable and
    r''' by ``|delta snap| * 4 ulp``.
    """
    return t + 4 * np.spacing(np.abs(t))


def _horner(table):
    """
    Per piece ``[c0, c1, c2, c3, c4, c2/2, c3/2, c3/6]``, shape (8, ...).

    ``table`` (..., 5) is a piece table (rows ``[p0, v0, a0, j0, snap]``):
    the constants of :func:`_evaluate`'s Horner steps, component first so
    that one gather serves them all.
    """
    c = np.moveaxis(table, -1, 0)
    return np.concatenate([c, c[2:3] / 2, c[3:4] / 2, c[3:4] / 6])


def _quartic(h, tau):
    """
    Return the states from gathered Horner constants ``h`` (8, ...) at ``tau``.

    The arithmetic of the expanded quartic ``c0 + tau (c1 + tau (c2/2 +
    tau (c3/6 + tau c4/24)))`` and its derivatives, step for step (only
    ``tau c4`` is formed once), so the same bits.
    """
    c0, c1, c2, c3, c4, c2h, c3h, c3s = h
    tc4 = tau * c4
    out = np.empty(np.shape(tau) + (ORDER + 1,))
    out[..., 4] = c4
    out[..., 3] = c3 + tc4
    out[..., 2] = c2 + tau * (c3 + tc4 / 2)
    out[..., 1] = c1 + tau * (c2 + tau * (c3h + tc4 / 6))
    out[..., 0] = c0 + tau * (c1 + tau * (c2h + tau * (c3s + tc4 / 24)))
    return out


def _evaluate(starts, table, t, horner=None):
    """
    Evaluate a piece table: the quartic of each time's piece (Horner).

    ``starts`` (P,) are the piece start times, the first ``-inf``;
    ``table`` (P, 5) holds each piece's ``[p0, v0, a0, j0, snap]`` at its
    start (``horner``: its :func:`_horner`, if at hand).  Returns ``[r,
    r', r'', r''', r'''']``, shape ``t.shape + (5,)``.
    """
    t = np.asarray(t, dtype=float)
    idx = np.searchsorted(starts, _nudged(t), side='right') - 1
    idx = np.maximum(idx, 0)
    h = (_horner(table) if horner is None else horner)[:, idx]
    tau = np.where(idx > 0, t - starts[idx], 0.0)
    return _quartic(h, tau)


def _evaluate_stacked(searched, stacked, t):
    """
    :func:`_evaluate` for J piece tables at once, shape (J, ..., 5).

    ``searched`` holds each table's own start times (searched one by
    one, so each time finds the very piece it finds alone); ``stacked``
    the tables padded to one length: ``(J, P)`` starts and their
    :func:`_horner` constants ``(8, J, P)``.  The arithmetic is
    :func:`_evaluate`'s, so the result is bit for bit the stack of the
    single evaluations.
    """
    t = np.asarray(t, dtype=float)
    tn = _nudged(t)
    idx = np.stack([st.searchsorted(tn, side='right') for st in searched])
    idx = np.maximum(idx - 1, 0)
    starts, horner = stacked
    jj = np.arange(len(searched)).reshape((-1,) + (1,) * t.ndim)
    tau = np.where(idx > 0, t - starts[jj, idx], 0.0)
    return _quartic(horner[:, jj, idx], tau)


def _resting(t, motion_end):
    """Whether every (finite) time of ``t`` is at or after ``motion_end``."""
    return bool(t.size) and t.min() >= motion_end and t.max() < math.inf


def _rest_states(last, t):
    """
    :func:`_evaluate` at times after every move: the last pieces, (J, ..., 5).

    ``last`` (J, 5) holds each joint's last piece, a hold ``[r, 0, 0, 0,
    0]``; at a time ``tau >= 0`` after its start the quartic is ``r +
    tau * 0`` and zero derivatives, which is what this returns without
    the search and the Horner steps (the same bits).
    """
    out = np.zeros((len(last),) + t.shape + (ORDER + 1,))
    out[..., 0] = (last[:, 0] + 0.0).reshape((-1,) + (1,) * t.ndim)
    return out


def _pieces(start, moves):
    """
    Piece table of moves ``(t0, p0, profile)`` from rest at ``start``.

    One piece per segment of every move, plus a hold piece before the first
    move and after each, so evaluation is one search and one quartic
    whatever the number of moves.  (Filled in place: it is built for every
    joint of every planned or preempting move.)
    """
    moves = [(t0, pos, prof, prof.duration) for t0, pos, prof in moves]
    n = 1 + sum((len(prof._coef) if dur > 0 else 0) + 1
                for _, _, prof, dur in moves)
    starts = np.empty(n)
    coef = np.zeros((n, ORDER + 1))
    starts[0] = -math.inf
    coef[0, 0] = start
    i = 1
    for t0, pos, prof, dur in moves:
        if dur > 0:
            m = len(prof._coef)
            np.add(t0, prof._starts[:-1], out=starts[i:i + m])
            coef[i:i + m] = prof._coef
            coef[i:i + m, 0] += pos
            i += m
        starts[i] = t0 + dur
        coef[i, 0] = pos + prof.distance
        i += 1
    return starts, coef


def _end(segs):
    """State ``(r, r', r'', r''')`` after segments ``(snap, duration)``."""
    return _end_from((0.0, 0.0, 0.0, 0.0), segs)


def _clean(segs):
    """
    Drop empty segments and merge neighbours of equal snap.

    Segments shorter than 1e-13 of the whole (root-finding rounding, e.g.
    a plateau that should be absent) count as empty.
    """
    floor = 1e-13 * sum(h for _, h in segs)
    out = []
    for s, h in segs:
        if h <= floor:
            continue
        if out and out[-1][0] == s:
            out[-1] = (s, out[-1][1] + h)
        else:
            out.append((s, h))
    return out


def _mirror(half):
    """Whole move from its first half: ``u(T - t) = -u(t)``."""
    return _clean(half + [(-s, h) for s, h in reversed(half)])


def _coefficient_rows(segs, state=(0.0, 0.0, 0.0, 0.0)):
    """
    Start state ``(r, r', r'', r''', snap)`` of each segment, and the end.

    A segment of zero snap that starts at zero jerk holds its
    acceleration: in these profiles either the peak (an acceleration
    plateau) or zero (a cruise).  At a cruise, rounding leaves an
    acceleration of an ulp or so of the peak, which the cruise
    integrates into its velocity and position: a cruise 1e10 times
    longer than the ramps (extreme bound ratios) exceeded the velocity
    bound by 1e-5 relative.  So an acceleration below half the peak so
    far is set to zero there, where it would move the velocity by more
    than 16 ulp over the cruise; below that it is rounding like any other
    and kept (and the profile keeps the bits it always had).
    """
    rows = []
    x, v, a, jk = state
    top = abs(a)
    for s, h in segs:
        if (s == 0.0 and jk == 0.0 and abs(a) < top / 2
                and abs(a) * h > 16 * _EPS * abs(v)):
            a = 0.0                                   # a cruise
        top = max(top, abs(a))
        rows.append((x, v, a, jk, s))
        x += h * (v + h * (a / 2 + h * (jk / 6 + h * s / 24)))
        v += h * (a + h * (jk / 2 + h * s / 6))
        a += h * (jk + h * s / 2)
        jk += h * s
    return rows, (x, v, a, jk)


def _coefficients(segs, state=(0.0, 0.0, 0.0, 0.0)):
    """Start state ``[r, r', r'', r''', snap]`` of each segment, (n, 5)."""
    rows, end = _coefficient_rows(segs, state)
    return np.array(rows, dtype=float).reshape(-1, 5), end


def _extremes(coef, durations):
    """
    Exact signed extremes of r', r'', r''' over the segments.

    Returns ``{'v': (min, max), 'a': ..., 'j': ...}``.  Within a segment
    r''' is linear, r'' has its extremum where r''' = 0 and r' where
    r'' = 0 (closed-form roots), so checking those instants and the ends
    is exact.  (One loop over plain floats: it runs for every candidate
    of every plan.)
    """
    vlo = vhi = alo = ahi = jlo = jhi = 0.0
    if isinstance(coef, np.ndarray):
        coef = coef.tolist()
    for (_, v0, a0, j0, s), h in zip(coef, durations):
        for x in (j0, j0 + s * h):
            if x < jlo:
                jlo = x
            if x > jhi:
                jhi = x
        if s != 0.0 and 0.0 < -j0 / s < h:
            times = (h, -j0 / s)
        else:
            times = (h,)
        for t in times:
            x = a0 + t * (j0 + t * s / 2)
            if x < alo:
                alo = x
            if x > ahi:
                ahi = x
        times = [h]
        if s != 0.0:
            disc = j0 * j0 - 2 * s * a0
            if disc >= 0.0:
                sq = math.sqrt(disc)
                times += [t for t in ((-j0 + sq) / s, (-j0 - sq) / s)
                          if 0.0 < t < h]
        elif j0 != 0.0 and 0.0 < -a0 / j0 < h:
            times.append(-a0 / j0)
        for t in times:
            x = v0 + t * (a0 + t * (j0 / 2 + t * s / 6))
            if x < vlo:
                vlo = x
            if x > vhi:
                vhi = x
    return {'v': (vlo, vhi), 'a': (alo, ahi), 'j': (jlo, jhi)}


def _valid(segs, p, v, a, j, d):
    """Whether a whole move keeps every bound and ends at rest at p > 0."""
    if not segs:
        return p == 0.0
    durations = [h for _, h in segs]
    rows, (x, ve, ae, je) = _coefficient_rows(segs)
    snaps = [abs(s) for s, _ in segs]
    if all(s == s for s in snaps) and max(snaps) > d * (1 + _TOL):
        return False                 # (NaN snaps fall through, as before)
    ext = _extremes(rows, durations)
    for key, bound in (('v', v), ('a', a), ('j', j)):
        if max(-ext[key][0], ext[key][1]) > bound * (1 + _TOL):
            return False
    if ext['v'][0] < -_TOL * v:                    # no reversal
        return False
    T = sum(durations)
    return (abs(x - p) <= _TOL * p and abs(ve) <= 1e-9 * p / T
            and abs(ae) <= 1e-9 * p / T ** 2
            and abs(je) <= 1e-9 * p / T ** 3)


def _distance_per_snap(t1, t2, t3, t4):
    """Distance of the profile with unit snap and the given phases."""
    return t1 * (t1 + t2) * (2 * t1 + t2 + t3) * (4 * t1 + 2 * t2 + t3 + t4)


def _phases(p, v, a, j, d):
    """Greedy (make4-style) phase durations for a distance p >= 0."""
    if p == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    t1_p = (p / (8 * d)) ** 0.25
    t1 = min(t1_p, j / d, math.sqrt(a / d), (v / (2 * d)) ** (1 / 3))
    # t2: jerk plateau, limited by a, v and the distance.
    t2_a = a / (d * t1) - t1
    t2_v = (-3 * t1 + math.sqrt(t1 * t1 + 4 * v / (d * t1))) / 2

    def dist2(t2):
        return 2 * d * t1 * (t1 + t2) * (2 * t1 + t2) ** 2 - p

    t2 = max(0.0, min(t2_a, t2_v))
    if t1 == t1_p or dist2(0.0) >= 0.0:
        t2 = 0.0        # t1 was set by the distance (dist2(0) = 0 but rounding)
    elif t2 > 0.0 and dist2(t2) > 0.0:
        t2 = _root(dist2, 0.0, t2)
    # t3: acceleration plateau, limited by v and the distance.
    acc = d * t1 * (t1 + t2)
    b = 2 * t1 + t2
    t3_v = v / acc - b
    t3_d = (-3 * b + math.sqrt(b * b + 4 * p / acc)) / 2
    t3 = max(0.0, min(t3_v, t3_d))
    # t4: what distance remains, at the peak velocity.
    vel = acc * (b + t3)
    t4 = max(0.0, p / vel - (2 * b + t3))
    # Clean rounding-level phases: each relative to the phases it is
    # computed from (t1 is always a whole phase, however short).
    return (t1, _clean_phase(t2, t1), _clean_phase(t3, b),
            _clean_phase(t4, 2 * b + t3))


def _clean_phase(tk, scale):
    """Zero a phase ``tk`` that is rounding-level against ``scale``."""
    return 0.0 if tk < 1e-12 * scale else tk


def _positive_lobe(apk, j, d):
    """Fastest jerk lobe of area ``apk``: up, plateau at j if reached, down."""
    j1 = min(math.sqrt(apk * d), j)
    return [(d, j1 / d), (0.0, max(apk / j1 - j1 / d, 0.0)), (-d, j1 / d)]


def _split(sigma, a, j):
    """Family parameter -> (peak acceleration, acceleration plateau)."""
    if sigma <= a:
        return sigma, 0.0
    return a, (sigma - a) / j


def _moves(apk, d):
    """
    Whether a half of peak acceleration ``apk`` moves (its ramps are > 0).

    A root finder on ``[0, top]`` also tries peaks near zero, where
    ``apk * d`` underflows (tiny bounds) and the ramps ``sqrt(apk d) / d``
    would divide by zero: below the smallest normal float the half is
    taken as not moving, as it does not to any representable distance.
    """
    return apk * d >= _TINY


def _free_half(sigma, a, j, d):
    """Half of a 'free' move: negative part ends on its ramp or plateau."""
    apk, hold = _split(sigma, a, j)
    if not _moves(apk, d):
        return []
    k = min(math.sqrt(2 * apk * d), j)
    return _positive_lobe(apk, j, d) + [
        (0.0, hold), (-d, k / d), (0.0, max(apk - k * k / (2 * d), 0.0) / k)]


def _touch_half(sigma, rho, a, j, d):
    """Half of a 'touch' move: the tail takes back ``rho`` of the jerk."""
    apk, hold = _split(sigma, a, j)
    if not _moves(apk, d):
        return []
    c = 0.5 + rho - rho * rho / 2     # negative area = c k^2 / d (+ k h2)
    k = min(math.sqrt(apk * d / c), j)
    h2 = max(apk - c * k * k / d, 0.0) / k
    return _positive_lobe(apk, j, d) + [
        (0.0, hold), (-d, k / d), (0.0, h2), (d, rho * k / d)]


def _root(f, lo, hi):
    """
    Brent's method to full precision on a bracket with a sign change.

    Where Brent's method falls back on bisection it halves the bracket:
    on a bracket over hundreds of decades (extreme bound ratios: a root
    near zero in ``[0, 1e90]``) that needs more than its 200 iterations.
    Then the bracket is first brought within an octave by bisecting its
    exponent (:func:`_octave`), and solved again.  (Only then: where
    Brent's method converges, the root is the one it always gave.)
    """
    try:
        return brentq(f, lo, hi, xtol=1e-300, rtol=4 * _EPS, maxiter=200)
    except RuntimeError:
        lo, hi = _octave(f, lo, hi)
    return brentq(f, lo, hi, xtol=1e-300, rtol=4 * _EPS, maxiter=200)


def _octave(f, lo, hi):
    """
    Narrow a bracket ``0 <= lo < hi`` with a sign change by exponents.

    Returns a bracket with the same sign change and ``hi <= 2 lo`` (or
    ``lo = 0`` and ``hi`` below 1e-300): about a dozen evaluations of
    ``f`` over the whole float range, where halving needs a thousand.
    (At most 64 steps of each kind: a bracket beyond the float range,
    ``hi = inf``, is returned unchanged for brentq to refuse.)
    """
    side = f(lo) > 0.0                 # the sign at lo (the root is not lo)
    if lo == 0.0:
        x = hi
        for _ in range(64):
            if not (x > 1e-300 and (f(x) > 0.0) != side):
                break
            hi, x = x, x * 2.0 ** -64
        if (f(x) > 0.0) != side:
            return 0.0, x
        lo = x
    for _ in range(64):
        if not hi > 2.0 * lo:
            break
        mid = math.sqrt(lo) * math.sqrt(hi)
        if (f(mid) > 0.0) == side:
            lo = mid
        else:
            hi = mid
    return lo, hi


def _grow(f, start):
    """Smallest ``start * 2**k`` with ``f >= 0`` (f increasing), or None."""
    x = start
    for _ in range(2100):
        if f(x) >= 0.0:
            return x
        x *= 2.0
    return None


def _touch_end(sigma, rho, a, j, d):
    """
    Return ``_end(_touch_half(sigma, rho, a, j, d))[:2]``: r and r' at T/2.

    The same arithmetic, without the segment lists (Newton calls it a
    dozen times a plan).
    """
    if sigma <= a:                                    # _split
        apk, hold = sigma, 0.0
    else:
        apk, hold = a, (sigma - a) / j
    if not _moves(apk, d):
        return 0.0, 0.0
    c = 0.5 + rho - rho * rho / 2
    k = min(math.sqrt(apk * d / c), j)
    h2 = max(apk - c * k * k / d, 0.0) / k
    j1 = min(math.sqrt(apk * d), j)                   # _positive_lobe
    x = vel = acc = jk = 0.0
    for s, h in ((d, j1 / d), (0.0, max(apk / j1 - j1 / d, 0.0)),
                 (-d, j1 / d), (0.0, hold), (-d, k / d), (0.0, h2),
                 (d, rho * k / d)):
        x += h * (vel + h * (acc / 2 + h * (jk / 6 + h * s / 24)))
        vel += h * (acc + h * (jk / 2 + h * s / 6))
        acc += h * (jk + h * s / 2)
        jk += h * s
    return x, vel


def _touch_newton(p, v, a, j, d, s0, x0, s1, x1):
    """
    Solve the 'touch' half by Newton in ``(sigma, rho)``, or None.

    ``r'(T/2) = v`` and ``r(T/2) = p/2``, started by interpolating
    between the family's ends (``rho = 0``: ``s0``, offset ``x0 < 0``;
    ``rho = 1``: ``s1``, ``x1 >= 0``).  None when it does not converge to
    rounding inside ``0 <= rho <= 1``; the caller then uses nested roots.
    (On plain floats but for the 2x2 solve: the same arithmetic as on
    2-vectors, for a fraction of the cost.)
    """
    half = p / 2
    w = -x0 / (x1 - x0)
    z0, z1 = s0 + w * (s1 - s0), w

    def f(z0, z1):
        x, vel = _touch_end(z0, z1, a, j, d)
        return (vel - v) / v, (x - half) / half

    f0, f1 = f(z0, z1)
    for _ in range(30):
        if abs(f0) <= 4 * _EPS and abs(f1) <= 4 * _EPS:
            return _touch_half(z0, z1, a, j, d)
        h0, h1 = 1e-7 * z0, 1e-7
        d0 = h0 if z0 + h0 <= np.inf else -h0
        g0, g1 = f(z0 + d0, z1 + 0.0)
        d1 = h1 if z1 + h1 <= 1.0 else -h1
        e0, e1 = f(z0 + 0.0, z1 + d1)
        jac = np.array([[(g0 - f0) / d0, (e0 - f0) / d1],
                        [(g1 - f1) / d0, (e1 - f1) / d1]])
        try:
            step = np.linalg.solve(jac, np.array([-f0, -f1]))
        except np.linalg.LinAlgError:
            return None
        z0, z1 = z0 + step[0], z1 + step[1]
        if not (z0 > 0.0 and 0.0 <= z1 <= 1.0):
            return None
        f0, f1 = f(z0, z1)
    return None


@functools.lru_cache(maxsize=64)
def _free_top(v, a, j, d):
    """
    Return where the 'free' family reaches the velocity bound: (sigma, r(T/2)).

    Independent of the distance, so computed once per bound set (a
    robot plans every goal with the same bounds); None when the family
    never reaches ``v``.
    """
    def free_v(sigma):
        return _end(_free_half(sigma, a, j, d))[1] - v

    top = _grow(free_v, a)
    if top is None:
        return None
    sigma_top = _root(free_v, 0.0, top)
    return sigma_top, _end(_free_half(sigma_top, a, j, d))[0]


@functools.lru_cache(maxsize=64)
def _touch_top(v, a, j, d, sigma_top):
    """Return the 'touch' family at ``rho = 1``: (sigma, r(T/2)), per bound set."""
    def fv(s):
        return _end(_touch_half(s, 1.0, a, j, d))[1] - v

    top = _grow(fv, sigma_top)
    sigma_one = _root(fv, 0.0, top)
    return sigma_one, _end(_touch_half(sigma_one, 1.0, a, j, d))[0]


def _optimal_halves(p, v, a, j, d):
    """
    Candidate first halves ``(structure, segments)`` for a distance p > 0.

    See the module docstring.  A family whose equations have no solution
    in its range is skipped; the caller validates what is returned.  The
    roots that do not depend on ``p`` (where a family reaches ``v``) are
    cached per bound set: the same floats as solving them again.
    """
    half = p / 2

    def free_x(sigma):
        return _end(_free_half(sigma, a, j, d))[0] - half

    found = _free_top(v, a, j, d)
    if found is None:
        return []
    sigma_top, x_top = found               # the free family reaches v
    if x_top - half >= 0.0:
        return [('free', _free_half(_root(free_x, 0.0, sigma_top),
                                    a, j, d))]
    out = []

    def sigma_of(rho):
        def fv(s):
            return _end(_touch_half(s, rho, a, j, d))[1] - v
        top = _grow(fv, sigma_top)
        return _root(fv, 0.0, top)

    def touch_x(rho):
        return _end(_touch_half(sigma_of(rho), rho, a, j, d))[0] - half

    try:
        sigma_one, x_one = _touch_top(v, a, j, d, sigma_top)
        full = x_one - half
        if full >= 0.0:
            touch = _touch_newton(p, v, a, j, d, sigma_top, x_top - half,
                                  sigma_one, full)
            if touch is None:               # safe, slower: nested roots
                rho = _root(touch_x, 0.0, 1.0)
                touch = _touch_half(sigma_of(rho), rho, a, j, d)
            out.append(('touch', touch))
        else:
            top = _touch_half(sigma_one, 1.0, a, j, d)
            out.append(('plateau', top + [(0.0, -full / v)]))
    except (ValueError, RuntimeError, ZeroDivisionError):
        pass
    return out


def _samples(h, ts):
    """
    Duration ``h`` rounded up to whole samples of ``ts``: at least one if > 0.

    A duration within 1e-9 samples above a whole number stays at it
    (rounding of an exact multiple); one far shorter than a sample
    (extreme bound ratios) is one sample, not none, which would drop it.
    """
    n = math.ceil(h / ts - 1e-9)
    return (n if n > 0 or h <= 0.0 else 1) * ts


def _quantized_half(half, p, ts):
    """
    Round a half's segments up to whole samples and re-solve the levels.

    The positive snap segments get level ``alpha``, the negative ones
    ``-beta``: ``r''(T/2) = 0`` and ``r(T/2) = p/2`` are linear in them.
    Returns the new half, or None (the caller validates the bounds).
    """
    half = _clean(half)
    durs = [_samples(h, ts) for _, h in half]
    unit = []
    for sign in (1.0, -1.0):
        segs = [(sign if s * sign > 0 else 0.0, h)
                for (s, _), h in zip(half, durs)]
        unit.append(_end(segs))
    m = np.array([[unit[0][2], unit[1][2]], [unit[0][0], unit[1][0]]])
    try:
        alpha, beta = np.linalg.solve(m, [0.0, p / 2])
    except np.linalg.LinAlgError:
        return None
    if not (alpha > 0.0 and beta > 0.0):
        return None
    return [(alpha if s > 0 else (-beta if s < 0 else 0.0), h)
            for (s, _), h in zip(half, durs)]


def _greedy(p, v, a, j, d, ts, quantize):
    """Plan the 15-segment profile: its segments and phases."""
    phases = _phases(p, v, a, j, d)
    if quantize:
        phases = tuple(_samples(tk, ts) for tk in phases)
    f = _distance_per_snap(*phases)
    snap = p / f if f > 0 else 0.0
    if not quantize:
        snap = min(snap, d)  # rounding: never above the bound
    elif p > 0.0 and not (math.isfinite(f) and snap >= _TINY):
        # Samples far longer than the move: the level p / f is not a
        # normal float (f overflows, or p / f underflows).
        raise ConfigurationError(
            'no plan for ts = %r: a move of %r in whole samples of it needs '
            'a snap level of %r / %r, outside the float range' % (ts, p, p, f))
    segs = [(float(sg) * snap, phases[i])
            for sg, i in zip(_SIGNS, _PHASE_OF_SEGMENT)]
    return segs, phases


@dataclass(frozen=True)
class Profile:
    """
    One planned point-to-point move, starting at rest at t = 0, r = 0.

    Attributes
    ----------
    distance : float
        Signed move distance p [unit].
    bounds : tuple of float
        ``(v, a, j, d)``: velocity, acceleration, jerk and snap bounds.
    durations : tuple of float
        Duration of every constant-snap segment [s] (none is empty).
    snaps : tuple of float
        Signed snap of every segment [unit/s^4].
    structure : str
        ``'free'``, ``'touch'``, ``'plateau'`` (time-optimal families) or
        ``'15-segment'`` (module docstring); ``' (stretched)'`` is
        appended by :func:`plan_synchronized`.
    ts : float or None
        Sampling time given to :func:`plan`, if any (the segments are
        whole samples of it when planned with ``quantize``).
    phases : tuple of float or None
        ``(t1, t2, t3, t4)`` [s] of a ``'15-segment'`` profile, else None.

    """

    distance: float
    bounds: tuple
    durations: tuple
    snaps: tuple
    structure: str
    ts: float = None
    phases: tuple = None
    _starts: np.ndarray = field(repr=False, compare=False, default=None)
    _coef: np.ndarray = field(repr=False, compare=False, default=None)
    _table: tuple = field(repr=False, compare=False, default=None)

    @property
    def duration(self):
        """Total time [s]: the sum of the segment durations."""
        d = self.__dict__.get('_duration')
        if d is None:                    # read often while planning goals
            d = float(self._starts[-1])
            object.__setattr__(self, '_duration', d)
        return d

    @property
    def snap(self):
        """Largest snap magnitude used, signed like the distance."""
        level = max((abs(s) for s in self.snaps), default=0.0)
        return math.copysign(level, self.distance)

    def segments(self):
        """Segment start times (n + 1, the last is the end) and snaps (n)."""
        return self._starts.copy(), np.array(self.snaps, dtype=float)

    def peaks(self):
        """Exact peak ``|r'''|``, ``|r''|``, ``|r'|``, ``|r''''|``: j, a, v, d."""
        ext = _extremes(self._coef, self.durations)
        out = {k: max(-lo, hi) for k, (lo, hi) in ext.items()}
        out['d'] = abs(self.snap)
        return out

    def active_bounds(self):
        """
        Which bounds the profile reaches: dict of name -> bool.

        A bound is reached when its exact peak (:meth:`peaks`) equals it
        to 1e-9 relative.
        """
        peaks = self.peaks()
        return {k: bool(peaks[k] >= b * (1 - 1e-9))
                for k, b in zip('vajd', self.bounds)}

    def evaluate(self, t):
        """
        Exact ``[r, r', r'', r''', r'''']`` at the times ``t``.

        Parameters
        ----------
        t : array_like, shape (...)
            Times [s] relative to the start of the move.

        Returns
        -------
        out : ndarray, shape (..., 5)

        """
        return _evaluate(*self._piece_table(), t)

    def _piece_table(self):
        """Return the piece table of the move alone, built on first use."""
        table = self._table
        if isinstance(table, tuple):
            return table
        table = (_pieces(0.0, [(0.0, 0.0, self)]) if table is None
                 else table.build())
        object.__setattr__(self, '_table', table)
        return table


def _make(distance, bounds, segs, structure, ts=None, phases=None,
          duration=None):
    """
    Profile of the signed distance from segments of the move |p|.

    Empty segments are dropped but neighbours are not merged, so the
    15-segment profile is evaluated exactly as before this planner.
    """
    segs = [(s, h) for s, h in segs if h > 0.0]
    sign = -1.0 if distance < 0 else 1.0
    segs = [(sign * s, h) for s, h in segs]
    durations = tuple(float(h) for _, h in segs)
    starts = np.array([0.0, *itertools.accumulate(durations)])  # = cumsum
    if duration is not None and len(segs):
        starts[-1] = duration
    coef, _ = _coefficients(segs)
    prof = Profile(distance=float(distance), bounds=tuple(bounds),
                   durations=durations,
                   snaps=tuple(float(s) for s, _ in segs),
                   structure=structure, ts=ts, phases=phases,
                   _starts=starts, _coef=coef.reshape(-1, 5))
    return prof


def _candidates(p, v, a, j, d, ts, quantize):
    """
    List the whole moves ``(structure, segments)`` for p > 0, unchecked.

    The caller validates (:func:`_valid`) only those that would win.
    """
    out = []
    for name, half in _optimal_halves(p, v, a, j, d):
        if quantize:
            if name == 'plateau':
                continue
            half = _quantized_half(half, p, ts)
            if half is None:
                continue
        out.append((name, _mirror(half)))
    return out


def plan(distance, v, a, j, d, ts=None, quantize=False):
    """
    Plan a time-optimal snap-limited point-to-point move.

    Parameters
    ----------
    distance : float
        Signed distance p [unit].
    v, a, j, d : float
        Bounds on |velocity| [unit/s], |acceleration| [unit/s^2], |jerk|
        [unit/s^3] and |snap| [unit/s^4], all finite and > 0.
    ts : float, optional
        Sampling time [s]; required for ``quantize``.
    quantize : bool
        Make every segment a whole number of samples, keeping the end
        position exact and every bound (module docstring).

    Returns
    -------
    Profile
        The shortest valid candidate (module docstring).  The 15-segment
        profile when no other is shorter by more than 1e-12 relative; it
        is then the very profile of the previous planner, bit for bit (but
        at extreme bound ratios, module docstring).

    Raises
    ------
    ConfigurationError
        A bound is not finite and > 0, the distance is not finite, or
        ``quantize`` without a valid ``ts``; or the distance (if not 0), a
        bound or ``ts`` lies outside :data:`DOMAIN` (module docstring).

    """
    p = _distance(distance)
    bounds = v, a, j, d = _bounds(v, a, j, d)
    if ts is not None:
        ts = _in_domain('ts', number('ts', ts, positive=True))
    elif quantize:
        raise ConfigurationError('ts is required to quantize the segments')
    if p == 0.0:
        return _make(p, bounds, [], '15-segment', ts, (0.0,) * 4)
    q = _in_domain('distance', abs(p))
    segs, phases = _greedy(q, v, a, j, d, ts, quantize)
    best = ('15-segment', segs, phases)
    length = sum(h for _, h in segs)
    for name, cand in _candidates(q, v, a, j, d, ts, quantize):
        total = sum(h for _, h in cand)
        # Ties: the 15-segment profile (a candidate that would not win
        # need not be validated).
        if total < length * (1 - 1e-12) and _valid(cand, q, v, a, j, d):
            best, length = (name, cand, None), total
    if best[2] is None:
        return _make(p, bounds, best[1], best[0], ts)
    t1, t2, t3, t4 = phases      # the end exactly as before this planner
    return _make(p, bounds, segs, best[0], ts, phases,
                 duration=8 * t1 + 4 * t2 + 2 * t3 + t4)


class Sequence:
    """
    A C^3 reference made of moves from a start position.

    ``r(t) = start`` until ``delay``; then the moves follow one another,
    each separated from the next by its dwell time, and after the last the
    reference holds its end position.

    Parameters
    ----------
    start : float
        Start position [unit].
    profiles : sequence of Profile
    dwells : sequence of float
        Dwell after each move [s] (length ``len(profiles)``; the last dwell
        extends :attr:`duration`).
    delay : float
        Start delay [s].

    """

    def __init__(self, start, profiles, dwells, delay=0.0):
        self.start = float(start)
        if not math.isfinite(self.start):
            raise ConfigurationError('start must be finite, got %r' % (start,))
        self.profiles = list(profiles)
        self.dwells = [number('dwell', w, nonnegative=True) for w in dwells]
        if len(self.dwells) != len(self.profiles):
            raise ConfigurationError(
                'dwells must have one entry per move: %d moves, %d dwells'
                % (len(self.profiles), len(self.dwells)))
        self.delay = number('delay', delay, nonnegative=True)
        starts, offsets = [], []
        t, pos = self.delay, self.start
        for prof, dwell in zip(self.profiles, self.dwells):
            starts.append(t)
            offsets.append(pos)
            t += prof.duration + dwell
            pos += prof.distance
        self.move_starts = np.array(starts)
        self.offsets = np.array(offsets)
        self.duration = t
        self.end = pos
        self._horner = None               # built on first evaluation
        self._motion_end = (float(self.move_starts[-1]
                                  + self.profiles[-1].duration)
                            if self.profiles else -math.inf)
        for bounds in {p.bounds for p in self.profiles if p.distance != 0.0}:
            check_time_base(bounds, self._motion_end)
        self._pieces = _pieces(self.start, list(zip(
            self.move_starts, self.offsets, self.profiles)))

    @property
    def motion_end(self):
        """End of the last move [s] (``-inf`` without moves): at rest after."""
        return self._motion_end

    @property
    def breakpoints(self):
        """Every instant where the snap may switch [s], sorted."""
        return self._pieces[0][1:]

    def truncated(self, t):
        """
        Return this sequence without the moves from ``t`` on.

        The piece table is a prefix of this one, so up to the end of the
        last kept move the two evaluate to the same bits; afterwards the
        truncated sequence holds that move's end.
        """
        keep = int(np.searchsorted(self.move_starts, t, side='left'))
        if keep == len(self.profiles):
            return self
        dwells = self.dwells[:keep]
        if dwells:
            dwells[-1] = 0.0
        return Sequence(self.start, self.profiles[:keep], dwells, self.delay)

    def evaluate(self, t):
        """
        Exact ``[r, r', r'', r''', r'''']`` at times ``t``, shape (..., 5).

        Vectorised: one ``searchsorted`` over the piece table and a Horner
        evaluation of the quartic of each point's piece.
        """
        t = np.asarray(t, dtype=float)
        if _resting(t, self.motion_end):
            return _rest_states(self._pieces[1][-1:], t)[0]
        if self._horner is None:
            self._horner = _horner(self._pieces[1])
        return _evaluate(*self._pieces, t, self._horner)


def _dwells(dwell, count):
    """One dwell per move: a number for all, or a list of ``count``."""
    if np.ndim(dwell) == 0:
        return [dwell] * count
    dwells = list(dwell)
    if len(dwells) != count:
        raise ConfigurationError(
            'dwell must be a number or have one entry per move (%d), got %d'
            % (count, len(dwells)))
    return dwells


def plan_sequence(moves, v, a, j, d, start=0.0, dwell=0.0, delay=0.0,
                  repeat=1, ts=None, quantize=False):
    """
    Plan a sequence of moves with shared bounds.

    Parameters
    ----------
    moves : sequence of float
        Signed distances [unit], e.g. ``[0.1, -0.1]`` for back-and-forth.
    v, a, j, d : float
        Bounds (see :func:`plan`).
    start : float
        Start position [unit].
    dwell : float or sequence of float
        Dwell after each move [s].
    delay : float
        Start delay [s].
    repeat : int
        How many times the move list is run, >= 1.
    ts, quantize
        See :func:`plan`.

    Returns
    -------
    Sequence

    """
    repeat = integer('repeat', repeat)
    moves = list(moves)
    dwells = _dwells(dwell, len(moves))
    profiles = [plan(m, v, a, j, d, ts=ts, quantize=quantize) for m in moves]
    return Sequence(start, profiles * int(repeat), dwells * int(repeat),
                    delay)


class MultiJointReference:
    """
    Independent sequences for J joints, evaluated together.

    Parameters
    ----------
    sequences : sequence of Sequence
        One per joint.

    """

    def __init__(self, sequences):
        self.sequences = list(sequences)
        if not self.sequences:
            raise ConfigurationError('at least one joint is required')
        self.duration = max(s.duration for s in self.sequences)
        self._stack = None

    @property
    def joints(self):
        """Return the number of joints J."""
        return len(self.sequences)

    def evaluate(self, t):
        """
        Exact states of every joint, shape (J, ..., 5).

        One search per joint, then one Horner evaluation for all joints
        over their stacked piece tables (bit for bit each sequence's own
        :meth:`Sequence.evaluate`).
        """
        if len(self.sequences) == 1:
            return self.sequences[0].evaluate(t)[None]
        t = np.asarray(t, dtype=float)
        if _resting(t, self.motion_end):
            return _rest_states(self._stacked()[2], t)
        stack = self._stacked()
        return _evaluate_stacked([s._pieces[0] for s in self.sequences],
                                 (stack[0], stack[3]), t)

    def _stacked(self):
        """
        Piece tables of all joints, padded to one length.

        Returns the starts (J, P), the coefficients (J, P, 5), each
        joint's last piece (J, 5) (its rest after its moves) and the
        :func:`_horner` constants (8, J, P).
        """
        if self._stack is None:
            tables = [s._pieces for s in self.sequences]
            n = max(len(st) for st, _ in tables)
            starts = np.full((len(tables), n), math.inf)
            coef = np.zeros((len(tables), n, ORDER + 1))
            for i, (st, tb) in enumerate(tables):
                starts[i, :len(st)] = st
                coef[i, :len(st)] = tb
            self._stack = (starts, coef,
                           np.array([tb[-1] for _, tb in tables]),
                           _horner(coef))
        return self._stack

    @property
    def motion_end(self):
        """End of the last move of any joint [s] (``-inf`` without moves)."""
        return max(s.motion_end for s in self.sequences)

    @property
    def ends(self):
        """End position of every joint, shape (J,)."""
        return np.array([s.end for s in self.sequences])

    def truncated(self, t):
        """Every joint without its moves that start at or after ``t``."""
        seqs = [s.truncated(t) for s in self.sequences]
        if all(a is b for a, b in zip(seqs, self.sequences)):
            return self
        return MultiJointReference(seqs)


def duration_floor(distance, v, a, j, d):
    """
    Return a lower bound of ``plan(distance, v, a, j, d).duration``, closed form.

    Any rest-to-rest move that keeps some of the bounds takes at least
    the time-optimal move under those bounds alone: ``p/v + v/a`` (or
    ``2 sqrt(p/a)`` when ``v`` is not reached) under the velocity and
    acceleration bounds, ``(32 p/j)^(1/3)`` under the jerk bound (bang-bang
    jerk) and ``(384 p/d)^(1/4)`` under the snap bound (the Chebyshev
    pattern of the module docstring).  The largest of them, less 1e-6
    relative for the planner's validation slack (1e-12) and rounding, is
    a floor for every profile :func:`plan` returns, quantised or not.
    Used to order preemption candidates before planning them.
    """
    p = abs(float(distance))
    if p == 0.0:
        return 0.0
    t_va = p / v + v / a if p * a >= v * v else 2.0 * math.sqrt(p / a)
    return (1 - 1e-6) * max(t_va, (32.0 * p / j) ** (1 / 3),
                            (384.0 * p / d) ** 0.25)


def _stretched(prof, duration):
    """``r(t T_p / T)``: the same move lasting ``duration >= T_p``."""
    if prof.distance == 0.0:
        segs = [(0.0, duration)] if duration > 0 else []
        return _make(0.0, prof.bounds, segs, 'rest', prof.ts)
    k = prof.duration / duration
    sign = -1.0 if prof.distance < 0 else 1.0
    segs = [(sign * s * k ** 4, h / k)
            for s, h in zip(prof.snaps, prof.durations)]
    name = prof.structure
    if k != 1.0:
        name += ' (stretched)'
    return _make(prof.distance, prof.bounds, segs, name, prof.ts,
                 duration=duration)


def scaled(prof, distance):
    """
    ``(distance / p) r(t)``: the same timing for another distance.

    Derivative ``n`` scales by ``|distance / p|``, so with
    ``|distance| <= |p|`` every bound still holds; the end is exactly
    ``distance`` (a zero distance rests for the same duration).
    """
    if prof.distance == 0.0:
        if distance != 0.0:
            raise ConfigurationError('cannot scale a zero move to %r'
                                     % (distance,))
        return prof
    # From rest every coefficient is linear in the distance: scale the
    # tables (no re-integration), and hold exactly ``distance`` after.
    k = float(distance) / prof.distance
    return Profile(distance=float(distance), bounds=prof.bounds,
                   durations=prof.durations,
                   snaps=tuple(s * k for s in prof.snaps),
                   structure=prof.structure + ' (scaled)', ts=prof.ts,
                   _starts=prof._starts, _coef=prof._coef * k,
                   _table=_Scaled(prof, k, float(distance)))


class _Scaled:
    """A scaled profile's own piece table, built on first use (scaled())."""

    def __init__(self, prof, k, distance):
        self.prof, self.k, self.distance = prof, k, distance

    def build(self):
        """Return the table: the original's, times k, at rest at the end."""
        starts, table = self.prof._piece_table()
        table = table * self.k
        table[-1] = [self.distance, 0.0, 0.0, 0.0, 0.0]
        return starts, table


def _s_curve(p, a, j, d):
    """
    Snap segments of a rest-to-rest third-order move of ``p >= 0``.

    The symmetric 7-segment jerk-limited profile (time-optimal for three
    bounds) of a quantity whose first, second and third derivatives are
    bounded by ``a``, ``j`` and ``d``: used for a velocity change, so the
    position's acceleration, jerk and snap keep their bounds.
    """
    if p <= 0.0:
        return []
    tj = min((p / (2 * d)) ** (1 / 3), j / d, math.sqrt(a / d))
    ta = min(a / (d * tj) - tj,
             (-3 * tj + math.sqrt(tj * tj + 4 * p / (d * tj))) / 2)
    ta = max(ta, 0.0)
    peak = d * tj * (tj + ta)
    tv = max((p - peak * (2 * tj + ta)) / peak, 0.0)
    return [(d, tj), (0.0, ta), (-d, tj), (0.0, tv), (-d, tj), (0.0, ta),
            (d, tj)]


def stop(state, v, a, j, d):
    """
    Bring a moving state to rest, every bound kept (a snap-limited stop).

    Two stages, each time-optimal on its own: the jerk and acceleration
    are brought to zero (bang-bang snap, a jerk plateau when ``j`` is
    reached; the acceleration overshoots no more than any continuation
    must), then the velocity is brought to zero by a 7-segment profile of
    the acceleration, jerk and snap (:func:`_s_curve`).

    Parameters
    ----------
    state : sequence of float
        Velocity, acceleration and jerk at the start.
    v, a, j, d : float
        Bounds.  The velocity is not controlled: it drifts in the first
        stage and falls monotonically in the second; the caller checks it
        exactly (``goals.check_bounds``).

    Returns
    -------
    Profile
        Starting at ``r = 0`` with the given derivatives (its coefficient
        table carries them), ending at rest at ``distance``; structure
        ``'stop'``.

    """
    v, a, j, d = _bounds(v, a, j, d)
    v0, a0, j0 = np.asarray(state, dtype=float).tolist()
    segs = []
    if a0 != 0.0 or j0 != 0.0:
        sw = a0 + j0 * abs(j0) / (2 * d)
        sg = 1.0 if sw > 0 or (sw == 0 and j0 > 0) else -1.0
        ah, jh = sg * a0, sg * j0          # the frame where a must fall
        jp = math.sqrt(max(d * ah + jh * jh / 2, 0.0))
        if jp <= j:
            segs += [(-sg * d, (jh + jp) / d), (sg * d, jp / d)]
        else:
            plateau = (ah + jh * jh / (2 * d) - j * j / d) / j
            segs += [(-sg * d, (jh + j) / d), (0.0, max(plateau, 0.0)),
                     (sg * d, j / d)]
    _, v1, _, _ = _end_from((0.0, v0, a0, j0), segs)
    sg = 1.0 if v1 > 0 else -1.0
    segs += [(-sg * s, h) for s, h in _s_curve(abs(v1), a, j, d)]
    segs = [(s, h) for s, h in segs if h > 0.0]
    coef, (x, _, _, _) = _coefficients(segs, (0.0, v0, a0, j0))
    durations = tuple(float(h) for _, h in segs)
    starts = np.array([0.0, *itertools.accumulate(durations)])  # = cumsum
    prof = Profile(distance=float(x), bounds=(v, a, j, d),
                   durations=durations,
                   snaps=tuple(float(s) for s, _ in segs), structure='stop',
                   _starts=starts, _coef=coef.reshape(-1, 5))
    return prof


def _end_from(state, segs):
    """State ``(r, r', r'', r''')`` after segments from ``state``."""
    x, v, a, jk = state
    for s, h in segs:
        x += h * (v + h * (a / 2 + h * (jk / 6 + h * s / 24)))
        v += h * (a + h * (jk / 2 + h * s / 6))
        a += h * (jk + h * s / 2)
        jk += h * s
    return x, v, a, jk


def plan_phase_synchronized(distances, bounds, duration=None, ts=None,
                            quantize=False):
    """
    Plan moves of several joints on one time base: scaled copies.

    The joint with the largest distance is planned time-optimally (or
    stretched to ``duration`` if that is longer); every other joint
    follows ``(p_j / p_max)`` times that profile, so all joints start and
    arrive together along a straight line in joint space (Ruckig's phase
    synchronisation).  With shared bounds every joint keeps them, and the
    duration is the slowest joint's optimum.  One plan per call, whatever
    the number of joints.

    Parameters
    ----------
    distances : sequence of float
        Signed distance of every joint [unit].
    bounds : sequence of float
        ``(v, a, j, d)`` shared by every joint.
    duration : float, optional
        Least duration [s] (an earliest arrival).
    ts, quantize
        See :func:`plan`: the lead's segments are whole samples, and so
        are the copies' (scaling keeps the durations); a stretch to
        ``duration`` does not keep them whole.

    Returns
    -------
    list of Profile
        One per joint, all of the same duration.

    """
    return _phase_copies(*_phase_lead(distances, bounds, duration, ts,
                                      quantize))


def _phase_lead(distances, bounds, duration, ts, quantize):
    """:func:`plan_phase_synchronized`'s one plan: (distances, lead, profile)."""
    distances = np.array([float(p) for p in distances])
    if not len(distances):
        raise ConfigurationError('distances must not be empty')
    lead = int(np.argmax(np.abs(distances)))
    prof = plan(distances[lead], *bounds, ts=ts, quantize=quantize)
    if duration is not None and duration > prof.duration:
        prof = _stretched(prof, float(duration))
    return distances, lead, prof


def _phase_copies(distances, lead, prof):
    """:func:`plan_phase_synchronized`'s profiles from :func:`_phase_lead`."""
    if prof.distance == 0.0:
        return [prof] * len(distances)
    return [prof if i == lead else scaled(prof, p)
            for i, p in enumerate(distances)]


def plan_synchronized(distances, bounds, ts=None):
    """
    Plan moves of several joints that start and arrive together.

    Each joint is planned time-optimally (:func:`plan`, duration ``T_j``);
    every profile is then stretched in time to ``T = max T_j``,
    ``r_j(t T_j / T)``, which keeps the end exact and scales derivative
    ``n`` by ``(T_j / T)^n <= 1``, so every joint keeps its bounds.  A
    zero distance gives a profile that rests for ``T``.

    Parameters
    ----------
    distances : sequence of float
        Signed distance of every joint [unit].
    bounds : sequence of float, or sequence of sequences
        ``(v, a, j, d)`` shared by every joint, or one such tuple per
        joint.
    ts : float, optional
        Stored on the profiles (quantised synchronisation is not
        provided: a stretch would move the switches off the sample grid).

    Returns
    -------
    list of Profile
        One per joint, all of duration ``T`` (exactly equal floats).

    """
    distances = [float(p) for p in distances]
    if not distances:
        raise ConfigurationError('distances must not be empty')
    if np.ndim(bounds) == 1:
        bounds = [tuple(bounds)] * len(distances)
    bounds = [tuple(b) for b in bounds]
    if len(bounds) != len(distances) or any(len(b) != 4 for b in bounds):
        raise ConfigurationError(
            'bounds must be one (v, a, j, d) or one per joint '
            '(%d joints)' % len(distances))
    profiles = [plan(p, *b, ts=ts) for p, b in zip(distances, bounds)]
    duration = max(prof.duration for prof in profiles)
    return [_stretched(prof, duration) for prof in profiles]


def plan_joints(n_joints, moves, v, a, j, d, scale=None, start=None,
                dwell=0.0, delay=0.0, repeat=1, ts=None, quantize=False,
                synchronize=False):
    """
    One call for J joints: the same move list, scaled per joint.

    Parameters
    ----------
    n_joints : int
        Number of joints J.
    moves : sequence of float
        Signed distances [unit] of the shared move list.
    v, a, j, d : float
        Bounds, shared (see :func:`plan`).
    scale : sequence of float, optional
        Per-joint factor on every distance (default 1).
    start : sequence of float, optional
        Per-joint start position (default 0).
    dwell, delay, repeat, ts, quantize
        See :func:`plan_sequence`.
    synchronize : bool
        Give every joint's k-th move the duration of the slowest joint's
        (:func:`plan_synchronized`), so all joints start and arrive
        together; not with ``quantize``.

    Returns
    -------
    MultiJointReference

    """
    n_joints = integer('n_joints', n_joints)
    scale = per_joint('scale', scale, n_joints, 1.0)
    start = per_joint('start', start, n_joints, 0.0)
    moves = [float(m) for m in moves]
    if not synchronize:
        return MultiJointReference([
            plan_sequence([m * sc for m in moves], v, a, j, d, start=st,
                          dwell=dwell, delay=delay, repeat=repeat, ts=ts,
                          quantize=quantize)
            for sc, st in zip(scale, start)])
    if quantize:
        raise ConfigurationError('synchronize is not available with quantize')
    repeat = integer('repeat', repeat)
    dwells = _dwells(dwell, len(moves))
    per_move = [plan_synchronized([m * sc for sc in scale], (v, a, j, d),
                                  ts=ts) for m in moves]
    return MultiJointReference([
        Sequence(st, [pm[i] for pm in per_move] * repeat, dwells * repeat,
                 delay)
        for i, st in enumerate(start)])
