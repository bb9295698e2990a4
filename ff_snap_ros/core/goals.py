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
Runtime goals: a reference that new targets extend or preempt, C^3 always.

The reference is a sum of *layers* on a time base shared by all joints::

    r(t) = base(t) + offset + sum_g layer_g(t)

``base`` is the planned :class:`~.trajectory.MultiJointReference` (the
``moves`` list, or a hold at the start); each accepted goal adds one layer,
a chain of rest-to-rest moves (one per goal point) that starts from zero,
so a layer contributes nothing, with all its derivatives, before it
begins.

Preemption by superposition
---------------------------
A goal accepted at the *switch* instant ``t_s`` first drops every move of
the base and of the older layers that has not begun by ``t_s`` ("replace
the rest of the motion"); the moves in progress finish.  Their end is the
current target ``c``.  The new layer moves by ``target - c``: from rest, so
the sum is exactly as smooth as its parts (C^3: r, r', r'', r''' are
continuous at ``t_s`` and everywhere) and it ends exactly at the target.
Bounds: the sum of the old motion and the new move must keep
``|r'| <= v, |r''| <= a, |r'''| <= j, |r''''| <= d`` at every instant.  The
planner tries, and keeps the earliest arrival among the feasible ones:

1. the time-optimal new move starting at ``t_s`` (``'immediate'``);
2. a new move planned within the *headroom* the old motion leaves, ``bound
   - max |old derivative|`` from ``t_s`` on, starting at ``t_s``
   (``'headroom'``; feasible by the triangle inequality);
3. the time-optimal move starting at a later switching instant of the old
   motion (``'deferred'``), up to the old motion's end (``'after'``,
   always feasible: the old motion is at rest then);
4. every joint stops (:func:`~.trajectory.stop`, snap-limited), then all
   move together to the target (``'stop'``, a :class:`Spliced`
   reference).

Every candidate is checked exactly, not on samples: between the merged
switching instants of all parts the sum is one quartic, whose extremes
of r', r'', r''' are found in closed form (:func:`check_bounds`); the
position is bounded on each interval by its end value and the velocity's
extremes.  The cost of preemption is the time lost against a move from
rest: at most the old motion's remaining duration (candidate 3).

The search, and what it costs
-----------------------------
The candidates are checked in the order of their arrival and the first
feasible one is taken; a candidate whose arrival is known only once
planned waits in line at a floor of it ('headroom', 'stop').  The stop
is planned first: it is taken at once when it arrives before any other
candidate could (their arrivals floored with the new move's
:func:`~.trajectory.duration_floor`, without planning it) and keeps the
bounds, the common case.  The headroom is dropped when even the room at
the switching instants would not beat 'after'.  The old motion is
evaluated once; the superposed candidates due before the stop are
checked together, each on its own merged instants; the stop's tail joint
by joint on its own pieces (joints are independent).  The choice is the
one of checking every candidate in order, and planning one takes about
1 ms (``bench/bench_goals.py``, docs/benchmarks.md).

Joints move together: every joint of a layer follows a scaled copy of the
lead joint's time-optimal profile (:func:`~.trajectory.plan_phase_synchronized`).
Several points are visited in turn, each from rest to rest; a point's
earliest arrival (relative to ``t_s``) stretches its move in time.

Everything here is deterministic in the switch instant, so the offline
loop replays a ROS run's goals exactly (:func:`replay`).
"""

from dataclasses import dataclass
import math
import uuid

import numpy as np

from . import trajectory as tr
from .errors import GoalRejected

__all__ = ['Goal', 'GoalPlan', 'GoalRecord', 'GoalReference', 'GoalTracker',
           'MAX_POINTS', 'STATES', 'ScaledLayer', 'Spliced', 'check_bounds',
           'plan_goal', 'replay', 'uuid_text']

#: Most points of one goal (bounds the cost of planning before any work).
MAX_POINTS = 1000
#: Relative slack of the exact bound checks (float rounding of the sum).
SLACK = 1e-9
#: Most later start instants tried for a preempting move.
MAX_DEFERRED = 4
#: Up to this many pieces, a tail is checked on plain floats.
SMALL = 48


@dataclass(frozen=True)
class Goal:
    """
    Target positions for every joint, visited in turn.

    Attributes
    ----------
    targets : ndarray, shape (P, J)
        Target of each joint at each point; NaN: the joint holds its
        target (the previous point's, or the current one).
    earliest : ndarray, shape (P,)
        Earliest arrival at each point [s] after the goal's start.

    """

    targets: np.ndarray
    earliest: np.ndarray

    def __post_init__(self):
        """Check shapes and values (GoalRejected with the reason)."""
        tg = np.array(self.targets, dtype=float)
        if tg.ndim != 2 or tg.shape[0] == 0:
            raise GoalRejected('a goal needs at least one point')
        if tg.shape[0] > MAX_POINTS:
            raise GoalRejected('%d points; at most %d'
                               % (tg.shape[0], MAX_POINTS))
        if np.any(np.isinf(tg)):
            raise GoalRejected('targets must be finite')
        ea = np.array(self.earliest, dtype=float).reshape(-1)
        if ea.shape != (tg.shape[0],):
            raise GoalRejected('one earliest arrival per point is required')
        if not np.all(np.isfinite(ea)) or np.any(ea < 0):
            raise GoalRejected('earliest arrivals must be finite and >= 0')
        object.__setattr__(self, 'targets', tg)
        object.__setattr__(self, 'earliest', ea)


class ScaledLayer:
    """
    One move of every joint as a scaled copy of the lead joint's move.

    ``layer_j(t) = (p_j / p_lead) lead(t)``, evaluated once for all
    joints; after the move each joint holds exactly ``p_j``.
    """

    def __init__(self, lead, distances):
        self.lead = lead                          # a Sequence, one move
        self.distances = np.array(distances, dtype=float)
        big = lead.end - lead.start
        self.ratios = (self.distances / big if big != 0.0
                       else np.zeros_like(self.distances))

    @property
    def joints(self):
        """Return the number of joints J."""
        return len(self.distances)

    @property
    def motion_end(self):
        """End of the move [s] (``-inf`` once truncated away)."""
        return self.lead.motion_end

    @property
    def ends(self):
        """Return the final contribution of every joint, shape (J,)."""
        if not self.lead.profiles:
            return np.zeros(self.joints)
        return self.distances

    @property
    def breakpoints(self):
        """Switching instants [s]."""
        return self.lead.breakpoints

    def evaluate(self, t):
        """States of every joint, shape (J, ..., 5)."""
        t = np.asarray(t, dtype=float)
        return self._from_lead(t, self.lead.evaluate(t))

    def _from_lead(self, t, x):
        """States of every joint from the lead's states ``x`` at ``t``."""
        out = self.ratios.reshape((-1,) + (1,) * x.ndim) * x[None]
        if self.lead.profiles:
            done = t >= self.lead.motion_end
            if np.any(done):
                out[:, done, :] = 0.0
                out[:, done, 0] = self.distances[:, None]
        return out

    def truncated(self, t):
        """Without its move if that starts at or after ``t``."""
        cut = self.lead.truncated(t)
        return self if cut is self.lead else ScaledLayer(cut, self.distances)


class GoalReference:
    """
    The runtime reference: base + offset + layers (module docstring).

    With no goal it evaluates to the base's very bits.
    """

    def __init__(self, base, layers=(), offset=None):
        self.base = base
        self.layers = list(layers)
        self.offset = (np.zeros(base.joints) if offset is None
                       else np.array(offset, dtype=float))

    @property
    def joints(self):
        """Return the number of joints J."""
        return self.base.joints

    @property
    def motion_end(self):
        """Time after which every joint rests [s] (``-inf``: always)."""
        return max([self.base.motion_end]
                   + [layer.motion_end for layer in self.layers])

    @property
    def duration(self):
        """End of the base (with its last dwell) or of the last move [s]."""
        return max(self.base.duration, self.motion_end)

    @property
    def ends(self):
        """Return the final position of every joint, shape (J,)."""
        out = self.base.ends + self.offset
        for layer in self.layers:
            out = out + layer.ends
        return out

    def evaluate(self, t):
        """Exact states of every joint, shape (J, ..., 5)."""
        out = self.base.evaluate(t)
        if not self.layers and not np.any(self.offset):
            return out
        out[..., 0] += self.offset.reshape((-1,) + (1,) * (out.ndim - 2))
        for layer in self.layers:
            out += layer.evaluate(t)
        return out

    def breakpoints(self, t_from):
        """Switching instants of every part at or after ``t_from``, sorted."""
        parts = [s.breakpoints for s in self.base.sequences]
        for layer in self.layers:
            parts += ([layer.breakpoints] if isinstance(layer, ScaledLayer)
                      else [s.breakpoints for s in layer.sequences])
        pts = np.concatenate(parts + [[t_from]])
        return np.unique(pts[pts >= t_from])

    def truncated(self, t_s, fold=None):
        """
        Return the motion left if nothing new begins at or after ``t_s``.

        Moves in progress are kept; layers that have ended by ``fold``
        (default ``t_s``: the earliest instant that is still evaluated) are
        folded into the offset (their end positions), so the number of
        layers stays bounded by the goals still moving.  A layer that ends
        between ``fold`` and ``t_s`` is kept: folded, it would read as its
        end position at instants before its end that are still to come.
        """
        fold = t_s if fold is None else min(float(fold), t_s)
        offset = self.offset.copy()
        layers = []
        for layer in self.layers:
            cut = layer.truncated(t_s)
            if cut.motion_end <= fold:
                offset = offset + cut.ends
            else:
                layers.append(cut)
        return GoalReference(self.base.truncated(t_s), layers, offset)

    def with_layer(self, layer):
        """Return this reference plus one more layer."""
        return GoalReference(self.base, self.layers + [layer], self.offset)

    def forget_before(self, t):
        """Drop what is only needed before ``t`` (nothing to drop here)."""
        return self


class Spliced:
    """
    ``head`` before the switch instant, ``tail`` from it on.

    The tail starts from the head's state at the switch (r, r', r'', r'''
    copied), so the whole is C^3; used when a goal stops the motion in
    progress instead of adding to it.
    """

    def __init__(self, head, switch, tail):
        self.head = head
        self.switch = float(switch)
        self.tail = tail

    @property
    def joints(self):
        """Return the number of joints J."""
        return self.tail.joints

    @property
    def motion_end(self):
        """Time after which every joint rests [s]."""
        return max(self.tail.motion_end, self.switch)

    @property
    def duration(self):
        """End of the last move [s]."""
        return max(self.tail.motion_end, self.switch)

    @property
    def ends(self):
        """Return the final position of every joint, shape (J,)."""
        return self.tail.ends

    def evaluate(self, t):
        """Exact states of every joint, shape (J, ..., 5)."""
        t = np.asarray(t, dtype=float)
        late = t >= self.switch
        if np.all(late):
            return self.tail.evaluate(t)
        out = self.head.evaluate(t)
        if np.any(late):
            out[:, late] = self.tail.evaluate(t[late])
        return out

    def breakpoints(self, t_from):
        """Switching instants at or after ``t_from`` (>= the switch)."""
        if t_from < self.switch:
            head = self.head.breakpoints(t_from)
            head = head[head < self.switch]
            return np.unique(np.concatenate(
                [head, self.tail.breakpoints(self.switch)]))
        return self.tail.breakpoints(t_from)

    def truncated(self, t_s, fold=None):
        """See :meth:`GoalReference.truncated` (``t_s`` >= the switch)."""
        return Spliced(self.head, self.switch, self.tail.truncated(t_s, fold))

    def with_layer(self, layer):
        """Return this reference plus one more layer (after the switch)."""
        return Spliced(self.head, self.switch, self.tail.with_layer(layer))

    def forget_before(self, t):
        """
        Drop the head once nothing before the switch is evaluated again.

        The values at or after ``t`` are unchanged; a node calls this with
        the first instant it will still evaluate, so memory stays bounded
        however many goals stop a motion.
        """
        if t >= self.switch:
            return self.tail.forget_before(t)
        return Spliced(self.head.forget_before(t), self.switch, self.tail)


@dataclass(frozen=True)
class GoalPlan:
    """
    An accepted goal: the reference to use from now on, and its timing.

    Attributes
    ----------
    reference : GoalReference
    switch : float
        ``t_s``: the reference is unchanged before this instant [s].
    begin : float
        When the new motion begins [s].
    arrivals : tuple of float
        Arrival at each point [s].
    targets : ndarray, shape (P, J)
        The targets, held joints filled in.
    method : str
        ``'rest'`` (nothing was moving), ``'immediate'``, ``'headroom'``,
        ``'deferred'`` or ``'after'`` (module docstring).
    candidates : int
        How many first moves were checked.

    """

    reference: GoalReference
    switch: float
    begin: float
    arrivals: tuple
    targets: np.ndarray
    method: str
    candidates: int

    @property
    def end(self):
        """Arrival at the last point [s]."""
        return self.arrivals[-1]


def _interval_extremes(c, h):
    """
    Exact extremes of r', r'', r''' on each interval of a quartic table.

    ``c`` (J, N, 5) holds ``[r, r', r'', r''', snap]`` at each interval
    start, ``h`` (N,) the interval lengths.  Returns (lo, hi), each three
    (J, N) arrays for (r', r'', r''').  The components are split into
    contiguous arrays first, and the two roots of r'' share their
    arithmetic: the check runs for every candidate of every goal.
    """
    v0, a0, j0, s = np.moveaxis(c[..., 1:5], -1, 0).copy()
    j1 = j0 + s * h
    a1 = a0 + h * (j0 + h * s / 2)
    v1 = v0 + h * (a0 + h * (j0 / 2 + h * s / 6))
    with np.errstate(divide='ignore', invalid='ignore'):
        quad = s != 0
        # r'' extremum where r''' = 0.
        ta = np.where(quad, -j0 / s, -1.0)
        ta = np.where((ta > 0) & (ta < h), ta, 0.0)
        am = a0 + ta * (j0 + ta * s / 2)
        # r' extrema where r'' = 0: s t^2 / 2 + j0 t + a0 = 0.
        disc = j0 * j0 - 2 * s * a0
        sq = np.sqrt(np.maximum(disc, 0.0))
        r = np.stack([np.where(quad, (-j0 + sq) / s,
                               np.where(j0 != 0, -a0 / j0, -1.0)),
                      np.where(quad, (-j0 - sq) / s, -1.0)])
        r = np.where(((disc >= 0) | ~quad) & (r > 0) & (r < h), r, 0.0)
        vm = v0 + r * (a0 + r * (j0 / 2 + r * s / 6))
    mn, mx = np.minimum, np.maximum            # in the order of a reduce
    lo = (mn(mn(mn(v0, v1), vm[0]), vm[1]), mn(mn(a0, a1), am), mn(j0, j1))
    hi = (mx(mx(mx(v0, v1), vm[0]), vm[1]), mx(mx(a0, a1), am), mx(j0, j1))
    return lo, hi


def check_bounds(reference, t_from, bounds, limits=None):
    """
    Whether ``reference`` keeps every bound at every instant after ``t_from``.

    Exact for r', r'', r''' and the snap (closed-form extremes of the sum
    between merged switching instants); the position is checked against
    ``limits`` conservatively (its value at each switching instant plus
    the velocity's extreme times the interval).

    Parameters
    ----------
    reference : GoalReference or Spliced
        The reference to check.
    t_from : float
        Start of the checked span [s].
    bounds : sequence of float
        ``(v, a, j, d)``.
    limits : (ndarray, ndarray), optional
        Per-joint position range (lo, hi).

    Returns
    -------
    (bool, dict)
        Whether it holds, and the peak of each of ``'v', 'a', 'j', 'd'``
        over all joints.

    """
    t = reference.breakpoints(t_from)
    return _check_states(t, reference.evaluate(t), bounds, limits)


def _check_states(t, x, bounds, limits):
    """:func:`check_bounds` of the states ``x`` (J, N, 5) at the instants ``t``."""
    limit = np.array(bounds) * (1 + SLACK)
    top = np.abs(x.reshape(-1, 5)).max(axis=0)   # each derivative's, at t
    at = top[1:]
    if np.any(at > limit):                        # cheap: at the switches
        return False, dict(zip('vajd', (float(p) for p in at)))
    h = np.diff(t)
    c = x[:, :-1, :]
    lo, hi = _interval_extremes(c, h)
    peaks = (np.array([np.maximum(-w.min(), u.max()) for w, u in zip(lo, hi)])
             if len(h) else np.zeros(3))
    # The last instant: beyond it everything holds still (r' .. r'''' of
    # the final state are zero up to rounding, and are checked too).
    end = np.abs(x[:, -1, 1:4]).max(axis=0)
    peaks = np.maximum(peaks, end)
    snap = float(top[4])
    peak = dict(v=float(peaks[0]), a=float(peaks[1]), j=float(peaks[2]),
                d=snap)
    ok = all(peak[k] <= b * (1 + SLACK) for k, b in zip('vajd', bounds))
    if ok and limits is not None:
        pos = x[:, :, 0]
        pad_lo = np.concatenate([np.minimum(lo[0], 0) * h,
                                 np.zeros((x.shape[0], 1))], axis=1)
        pad_hi = np.concatenate([np.maximum(hi[0], 0) * h,
                                 np.zeros((x.shape[0], 1))], axis=1)
        low, high = limits
        ok = bool(np.all(pos + pad_lo >= np.asarray(low)[:, None]) and
                  np.all(pos + pad_hi <= np.asarray(high)[:, None]))
    return ok, peak


def _check_pieces(mj, bounds):
    """
    Whether a multi-joint reference keeps the bounds from its start on.

    For a reference whose every joint starts moving at the same instant
    (the stop-then-move tail), with no position limits: each joint is
    checked on its own pieces, whose start states are its piece table's
    rows and within which the closed-form extremes of
    :func:`_interval_extremes` apply.  The joints are independent, so the
    merged instants of :func:`check_bounds` would only split pieces: the
    same peaks up to rounding, for one pass over the stacked tables and
    no evaluation.
    """
    if sum(len(q._pieces[0]) for q in mj.sequences) <= SMALL:
        return _check_pieces_small(mj, bounds)
    starts, table = mj._stacked()[:2]
    s = starts[:, 1:]                       # the first row is the hold before
    h = np.zeros_like(s)
    with np.errstate(invalid='ignore'):
        h[:, :-1] = s[:, 1:] - s[:, :-1]    # padding: inf - inf
    h[~np.isfinite(h)] = 0.0                # the last piece: checked at its start
    c = table[:, 1:]
    limit = np.array(bounds) * (1 + SLACK)
    top = np.abs(c.reshape(-1, 5)).max(axis=0)
    if np.any(top[1:] > limit):
        return False
    lo, hi = _interval_extremes(c, h)
    peaks = np.array([np.maximum(-w.min(), u.max()) for w, u in zip(lo, hi)])
    return bool(np.all(peaks <= limit[:3]))


def _check_pieces_small(mj, bounds):
    """
    :func:`_check_pieces` on plain floats, for few pieces (one joint).

    The same formulas as :func:`_interval_extremes` piece by piece, so
    the same peaks (an extreme at no interior instant is the value at
    the start, already counted); below :data:`SMALL` pieces a Python loop
    costs less than numpy's per-call overhead.
    """
    v, a, j, d = (b * (1 + SLACK) for b in bounds)
    pv = pa = pj = ps = 0.0
    for seq in mj.sequences:
        starts, table = seq._pieces
        if not np.all(np.isfinite(table)):
            return False
        rows = table.tolist()
        ends = starts.tolist()[1:] + [math.inf]
        for i in range(1, len(rows)):
            _, v0, a0, j0, s = rows[i]
            h = ends[i] - ends[i - 1]
            h = h if math.isfinite(h) else 0.0
            j1 = j0 + s * h
            a1 = a0 + h * (j0 + h * s / 2)
            v1 = v0 + h * (a0 + h * (j0 / 2 + h * s / 6))
            pj = max(pj, abs(j0), abs(j1))
            pa = max(pa, abs(a0), abs(a1))
            pv = max(pv, abs(v0), abs(v1))
            ps = max(ps, abs(s))
            quad = s != 0
            if quad:
                ta = -j0 / s
                if 0 < ta < h:
                    pa = max(pa, abs(a0 + ta * (j0 + ta * s / 2)))
            disc = j0 * j0 - 2 * s * a0
            if quad:
                if not disc >= 0:
                    continue
                sq = math.sqrt(max(disc, 0.0))
                roots = ((-j0 + sq) / s, (-j0 - sq) / s)
            else:
                roots = (-a0 / j0,) if j0 != 0 else ()
            for r in roots:
                if 0 < r < h:
                    pv = max(pv, abs(v0 + r * (a0 + r * (j0 / 2 + r * s / 6))))
    return pv <= v and pa <= a and pj <= j and ps <= d


def _check_tables(t, x, bounds, limits):
    """
    :func:`_check_states` of several state tables at once: a list of bool.

    ``x`` (C, J, n, 5) holds C tables at the instants ``t`` (C, n), each
    padded by repeating its last instant (an empty interval, which adds
    nothing).  The same elementwise arithmetic and the same maxima per
    table, in one pass.
    """
    if t.shape[1] == 1:                 # one instant: an empty interval
        t, x = np.repeat(t, 2, axis=1), np.repeat(x, 2, axis=2)
    limit = np.array(bounds) * (1 + SLACK)
    top = np.abs(x[..., 1:5]).max(axis=(1, 2))            # (C, 4) at t
    result = np.all(top <= limit, axis=1)
    sel = np.flatnonzero(result)       # the others fail at the instants
    if len(sel) == 0:
        return [False] * len(result)
    if len(sel) < len(result):
        t, x = t[sel], x[sel]
    ok = np.ones(len(sel), dtype=bool)
    h = np.diff(t, axis=1)[:, None, :]
    lo, hi = _interval_extremes(x[:, :, :-1, :], h)
    peaks = np.stack([np.maximum(-w.min(axis=(1, 2)), u.max(axis=(1, 2)))
                      for w, u in zip(lo, hi)], axis=1)   # (C, 3)
    # The last instant: beyond it everything holds still.
    end = np.abs(x[:, :, -1, 1:4]).max(axis=1)
    ok &= np.all(np.maximum(peaks, end) <= limit[:3], axis=1)
    if limits is not None and np.any(ok):
        pos = x[..., 0]
        zeros = np.zeros(pos.shape[:2] + (1,))
        pad_lo = np.concatenate([np.minimum(lo[0], 0) * h, zeros], axis=2)
        pad_hi = np.concatenate([np.maximum(hi[0], 0) * h, zeros], axis=2)
        low, high = (np.asarray(b)[None, :, None] for b in limits)
        ok &= np.all((pos + pad_lo >= low) & (pos + pad_hi <= high),
                     axis=(1, 2))
    result[sel] = ok
    return [bool(v) for v in result]


def _peaks(t, x):
    """Exact per-joint peaks of |r'|, |r''|, |r'''|, |r''''| of x at t, (J, 4)."""
    h = np.diff(t)
    out = np.abs(x[:, -1, 1:5])
    if len(h):
        lo, hi = _interval_extremes(x[:, :-1, :], h)
        out[:, :3] = np.maximum(out[:, :3], np.stack(
            [np.maximum(-w.min(axis=1), u.max(axis=1))
             for w, u in zip(lo, hi)], axis=1))
    out[:, 3] = np.abs(x[..., 4]).max(axis=1)
    return out


def _layer(profiles_per_point, starts):
    """Chain each joint's point-to-point moves into one layer, from zero."""
    n_joints = len(profiles_per_point[0])
    seqs = []
    for jj in range(n_joints):
        profs = [pp[jj] for pp in profiles_per_point]
        dwells = [0.0] * len(profs)
        for i in range(len(profs) - 1):
            dwells[i] = starts[i + 1] - (starts[i] + profs[i].duration)
        seqs.append(tr.Sequence(0.0, profs, dwells, starts[0]))
    return tr.MultiJointReference(seqs)


def _check_inputs(goal, current, bounds, limits):
    targets = goal.targets.copy()
    if targets.shape[1] != len(current):
        raise GoalRejected('the goal has %d joints, the reference %d'
                           % (targets.shape[1], len(current)))
    for p in range(len(targets)):            # NaN: hold the last target
        prev = current if p == 0 else targets[p - 1]
        gap = np.isnan(targets[p])
        targets[p, gap] = prev[gap]
    for name, b in zip('vajd', bounds):
        if not (math.isfinite(b) and b > 0):
            raise GoalRejected('infeasible bounds: %s = %r (finite and > 0 '
                               'required)' % (name, b))
    if limits is not None:
        low, high = (np.asarray(x, dtype=float) for x in limits)
        bad = (targets < low) | (targets > high)
        if np.any(bad):
            p, jj = np.argwhere(bad)[0]
            raise GoalRejected(
                'point %d: target %.9g of joint %d is beyond its position '
                'limits [%g, %g]' % (p, targets[p, jj], jj, low[jj],
                                     high[jj]))
    return targets


def plan_goal(reference, goal, t_s, bounds, limits=None, ts=None,
              quantize=False, keep=None):
    """
    Plan a goal that takes effect at ``t_s`` (module docstring).

    Parameters
    ----------
    reference : GoalReference or Spliced
        The reference in use; it is not changed.
    goal : Goal
        Targets and earliest arrivals.
    t_s : float
        Switch instant [s]: the first instant not yet published.
    bounds : sequence of float
        ``(v, a, j, d)``.
    limits : (array_like, array_like), optional
        Per-joint position range; targets outside are rejected, and the
        motion is kept inside (conservative check).
    ts, quantize
        Whole-sample segments for the moves (see ``trajectory.plan``);
        stops and stretched moves are not quantised.
    keep : float, optional
        The first instant still to be evaluated (default ``t_s``): the
        reference keeps every part that moves after it unchanged before
        the switch (:meth:`GoalReference.truncated`).

    Returns
    -------
    GoalPlan

    Raises
    ------
    GoalRejected
        With the reason; ``reference`` is untouched.

    """
    bounds = tuple(float(b) for b in bounds)
    old = reference.truncated(t_s, keep)
    current = old.ends
    targets = _check_inputs(goal, current, bounds, limits)
    try:
        new, begin, arrival, method, tried = _first_move(
            old, targets[0] - current, t_s, t_s + goal.earliest[0], bounds,
            limits, dict(ts=ts, quantize=quantize))
    except (ValueError, RuntimeError) as exc:
        raise GoalRejected('no plan: %s' % exc) from None
    arrivals, moves, starts = _later_points(targets, goal, t_s, arrival,
                                            bounds, ts, quantize)
    if moves:
        try:
            new = new.with_layer(_layer(moves, starts))
        except ValueError as exc:       # a move the time base cannot place
            raise GoalRejected('no plan for the points after the first: %s'
                               % exc) from None
    return GoalPlan(reference=new, switch=float(t_s), begin=float(begin),
                    arrivals=tuple(float(a) for a in arrivals),
                    targets=targets, method=method, candidates=tried)


def _later_points(targets, goal, t_s, arrival, bounds, ts, quantize):
    """
    Plan the moves from each target to the next, after the first.

    Each starts where the one before arrives (the first at ``arrival``)
    and lasts at least until its earliest arrival.  Returns the arrivals
    (the first's included), the moves and their start instants.
    """
    arrivals = [arrival]
    moves, starts = [], []
    for i in range(1, len(targets)):
        try:
            profs = tr.plan_phase_synchronized(
                targets[i] - targets[i - 1], bounds,
                duration=t_s + goal.earliest[i] - arrival, ts=ts,
                quantize=quantize)
        except (ValueError, RuntimeError) as exc:
            raise GoalRejected('no plan for point %d: %s' % (i, exc)) \
                from None
        moves.append(profs)
        starts.append(arrival)
        arrival = arrival + profs[0].duration
        arrivals.append(arrival)
    return arrivals, moves, starts


class _Motion:
    """
    The old motion from the switch ``t_s`` on, evaluated once.

    Its states at its own switching instants serve every candidate: the
    stops (the state at ``t_s``), the headroom (its exact peaks) and the
    checks of the superposed moves.  ``old.with_layer(layer)`` evaluates,
    at any instant from ``t_s`` on, to ``old`` plus ``layer`` (the layer
    is added last, after the parts of ``old`` in their order), so its
    exact check needs the old motion only at the layer's switching
    instants besides these: the instants and states :func:`check_bounds`
    of the sum would use, for less work.
    """

    def __init__(self, old, t_s):
        self.old = old
        self.t = old.breakpoints(t_s)             # t[0] == t_s
        self.x = old.evaluate(self.t)
        # A Spliced reference adds a layer only after its switch.
        self.additive = (not isinstance(old, Spliced)
                         or (t_s >= old.switch
                             and isinstance(old.tail, GoalReference)))

    def check(self, items, delta, bounds, limits):
        """
        Whether each ``old`` plus a superposed move keeps the bounds.

        ``items`` are ``(t_q, profile)``: the move ``ScaledLayer(
        Sequence(0, [profile], [0], t_q), delta)`` added from ``t_q`` on.
        All are checked at once: the old motion and every move are
        evaluated once, on the union of the instants; each sum is then
        checked on its own merged switching instants from its ``t_q`` on
        (the instants and states :func:`check_bounds` of that sum would
        use), the tables padded to one length by repeating their last
        instant.  The moves' piece tables are built as their Sequence
        would, without the objects.  Returns a list of bool.
        """
        if not self.additive:
            return [check_bounds(
                self.old.with_layer(_move_layer(t_q, prof, delta)), t_q,
                bounds, limits)[0] for t_q, prof in items]
        pieces, starts, horner = _move_tables(items)
        searched = [st for st, _ in pieces]
        t_q = np.array([t for t, _ in items])
        ends = np.array(delta, dtype=float)
        ratios = np.array([ends / prof.distance if prof.distance != 0.0
                           else np.zeros_like(ends) for _, prof in items])
        stop = np.array([[t + prof.duration] for t, prof in items])

        def layers(t, lead_x, rows):
            # ScaledLayer.evaluate of the moves ``rows``: (C, J, n, 5).
            x = ratios[rows, :, None, None] * lead_x[:, None]
            done = np.broadcast_to((t >= stop[rows])[:, None, :],
                                   x.shape[:3])
            x[done] = 0.0
            x[..., 0] = np.where(done, ends[None, :, None], x[..., 0])
            return x

        # First the old motion's own instants, where its states are known:
        # most moves that break a bound break it there (a necessary test
        # of the check below, which it would make first).
        rows = np.arange(len(items))
        x = layers(self.t, tr._evaluate_stacked(searched, (starts, horner),
                                                self.t), rows)
        x += self.x[None]
        mask = (self.t[None, :] >= t_q[:, None])[:, None, :, None]
        top = np.where(mask, np.abs(x[..., 1:5]), 0.0).max(axis=(1, 2))
        limit = np.array(bounds) * (1 + SLACK)
        result = np.all(top <= limit, axis=1)
        rows = np.flatnonzero(result)
        if len(rows) == 0:
            return [False] * len(items)
        t, lead_x, old_x = self._own_instants(rows, t_q, pieces,
                                              (starts, horner))
        x = layers(t, lead_x, rows)
        x += old_x
        result[rows] = _check_tables(t, x, bounds, limits)
        return [bool(v) for v in result]

    def _own_instants(self, rows, t_q, pieces, tables):
        """
        Return each sum's own instants from its ``t_q`` on, and the states.

        ``(t, move's lead states, old motion's states)`` of the moves
        ``rows``, the instant tables padded to one length by repeating
        their last instant.
        """
        starts, horner = tables
        searched = [st for st, _ in pieces]
        own = [np.unique(np.concatenate([self.t[self.t >= t_q[i]],
                                         searched[i][1:]])) for i in rows]
        if len(rows) == 1:
            t = own[0][None]
            lead_x = tr._evaluate(*pieces[rows[0]], own[0])[None]
            old_x = self.old.evaluate(own[0])[None]
            return t, lead_x, old_x
        grid, where = np.unique(np.concatenate(own), return_inverse=True)
        n = max(len(t) for t in own)
        cut = np.cumsum([len(t) for t in own])[:-1]
        idx = np.array([np.concatenate([i, np.full(n - len(i), i[-1])])
                        for i in np.split(where, cut)])
        t = grid[idx]                                      # (C, n)
        lead_x = tr._evaluate_stacked(
            [searched[i] for i in rows], (starts[rows], horner[:, rows]),
            grid)[np.arange(len(rows))[:, None], idx]
        old_x = np.moveaxis(self.old.evaluate(grid)[:, idx], 0, 1)
        return t, lead_x, old_x


def _move_tables(items):
    """
    Return the piece tables of the moves ``(t_q, profile)``.

    ``(pieces, starts, horner)``: each move's (starts, table), as its
    Sequence would build them, and all of them stacked for
    ``trajectory._evaluate_stacked``.
    """
    pieces = [tr._pieces(0.0, [(t_q, 0.0, prof)]) for t_q, prof in items]
    if all(prof is items[0][1] for _, prof in items):
        # One move from several instants: one table, and starts.
        starts = np.stack([st for st, _ in pieces])
        horner = np.broadcast_to(tr._horner(pieces[0][1])[:, None],
                                 (8, len(items), len(pieces[0][1])))
    else:
        m = max(len(st) for st, _ in pieces)
        starts = np.full((len(items), m), math.inf)
        coef = np.zeros((len(items), m, 5))
        for i, (st, tb) in enumerate(pieces):
            starts[i, :len(st)] = st
            coef[i, :len(st)] = tb
        horner = tr._horner(coef)
    return pieces, starts, horner


def _move_layer(t_q, prof, delta):
    """Return the superposed move of ``prof`` from ``t_q``, joints scaled."""
    return ScaledLayer(tr.Sequence(0.0, [prof], [0.0], t_q), delta)


def _stop_move(old, delta, t_s, earliest, bounds, grid, stopped):
    """
    Candidate 'stop': every joint stops (snap-limited), then all move together.

    Returns the move's plan (``trajectory._phase_lead``) and the arrival;
    the reference is built by :func:`_stop_then_move` only if it is
    checked (a stop that arrives later than another candidate is not).
    """
    x, stops = stopped
    t_stop = max(p.duration for p in stops)
    rest = x[:, 0] + np.array([p.distance for p in stops])
    move = tr._phase_lead(old.ends + delta - rest, bounds,
                          earliest - t_s - t_stop, grid.get('ts'),
                          grid.get('quantize', False))
    return move, t_s + t_stop + move[2].duration


def _stop_then_move(old, t_s, stopped, move):
    """Build the reference of candidate 'stop' (:func:`_stop_move`)."""
    x, stops = stopped
    t_stop = max(p.duration for p in stops)
    profs = tr._phase_copies(*move)
    seqs = [tr.Sequence(x[jj, 0], [stops[jj], profs[jj]],
                        [t_stop - stops[jj].duration, 0.0], t_s)
            for jj in range(len(x))]
    tail = GoalReference(tr.MultiJointReference(seqs))
    return Spliced(old, t_s, tail)


def _others_floor(t_s, old_end, earliest, later, lead, bounds):
    """
    Return a floor of every candidate's arrival but the stop's, unplanned.

    The arrivals of _first_move's queue with the new move's duration
    replaced by its :func:`~.trajectory.duration_floor` (every one is
    monotone in it): 'immediate', 'headroom' (a move with tighter bounds
    is no faster), 'deferred' from each of ``later``, and 'after'.
    """
    floor = tr.duration_floor(lead, *bounds)
    least = earliest - t_s
    out = min(max(old_end, t_s + max(floor, least)),          # immediate
              max(t_s + floor, earliest),                      # headroom
              max(old_end, old_end + max(floor, earliest - old_end)))
    if len(later):
        out = min(out, max(old_end, later[0] + floor))       # deferred
    return out


def _first_move(old, delta, t_s, earliest, bounds, limits, grid):
    """
    Plan the first point's move: (reference, begin, arrival, method, tried).

    The candidates of the module docstring are ordered by their arrival
    (known before any check, but for 'headroom' and 'stop', which wait
    in line at a floor of theirs until planned, then take their turn) and
    checked exactly in that order; the first feasible one is taken.
    'after' is always feasible.  How little of this is done in the common
    cases, with the same outcome: the module docstring.
    """
    return _FirstMove(old, delta, t_s, earliest, bounds, limits, grid).plan()


def _in_line(entry):
    """Order of the candidates' queue: arrival, then rank."""
    return entry[0], entry[1]


class _FirstMove:
    """The candidates of one first move (:func:`_first_move`), in line."""

    def __init__(self, old, delta, t_s, earliest, bounds, limits, grid):
        self.old, self.delta, self.t_s = old, delta, t_s
        self.earliest, self.bounds = earliest, bounds
        self.limits, self.grid = limits, grid
        self.old_end = max(old.motion_end, t_s)
        self.lead_ix = int(np.argmax(np.abs(delta)))
        self.unlimited = limits is None or (
            np.all(np.isneginf(limits[0])) and np.all(np.isposinf(limits[1])))
        self.fits, self.checked = {}, {}    # superposed moves; checks made

    def plan(self):
        """Return the first feasible candidate (see :func:`_first_move`)."""
        early = self._stop_first()
        if early is not None:
            return early
        self.lead = tr.plan(self.delta[self.lead_ix], *self.bounds,
                            **self.grid)
        if self.old.motion_end <= self.t_s:
            prof, arrive = self.fitted(self.t_s)
            return self.superposed(self.t_s, prof), self.t_s, arrive, \
                'rest', 0
        queue = self._queue()
        tried = 0
        while queue:
            arrive, rank, method, t_q, ref = queue.pop(0)
            if method == 'after':
                return (self.superposed(t_q, self.fitted(t_q)[0]), t_q,
                        arrive, method, tried + 1)
            if ref is None:
                planned = self._planned(queue, arrive, rank, method, t_q)
                if planned is None:
                    continue
                ref, arrive = planned
            tried += 1
            if method == 'stop':
                whole, ok = ((None, self.checked_stop)
                             if self.checked_stop is not None
                             else self.stop_ok(ref))
            else:
                ok = self._superposed_ok(queue, method, t_q, ref)
                whole = self.superposed(t_q, ref) if ok else None
            if ok:
                return whole, t_q, arrive, method, tried
        raise GoalRejected('no feasible first move')        # not reached

    def stop_ok(self, move):
        """Return the stop's reference for ``move`` and whether it is ok."""
        whole = _stop_then_move(self.old, self.t_s, self.stopped, move)
        return whole, (_check_pieces(whole.tail.base, self.bounds)
                       if self.unlimited
                       else check_bounds(whole, self.t_s, self.bounds,
                                         self.limits)[0])

    def _stop_first(self):
        """
        Plan the stop; return it if it is checked first and feasible.

        Mostly the stop wins, and it is the first candidate checked when
        it arrives before any other could (their arrivals bounded below
        without planning the new move): then nothing else is planned or
        evaluated.
        """
        old, t_s, delta, bounds = self.old, self.t_s, self.delta, self.bounds
        self.stop_move = self.checked_stop = None
        if old.motion_end <= t_s:
            return None
        self.motion = _Motion(old, t_s)
        x = self.motion.x[:, 0, :]
        self.stopped = x, [tr.stop(x[jj, 1:4], *bounds)
                           for jj in range(len(x))]
        later = self.motion.t[(self.motion.t > t_s)
                              & (self.motion.t < self.old_end)]
        if len(later) > MAX_DEFERRED:
            later = later[np.linspace(0, len(later) - 1,
                                      MAX_DEFERRED).astype(int)]
        self.later = later
        try:
            self.stop_move = _stop_move(old, delta, t_s, self.earliest,
                                        bounds, self.grid, self.stopped)
        except (ValueError, RuntimeError):   # raised where it was due
            self.stop_move = None
        if (self.stop_move is not None
                and self.stop_move[1] < _others_floor(
                    t_s, self.old_end, self.earliest, later,
                    delta[self.lead_ix], bounds)):
            whole, self.checked_stop = self.stop_ok(self.stop_move[0])
            if self.checked_stop:
                return whole, t_s, self.stop_move[1], 'stop', 1
        return None

    def fitted(self, t_q, prof=None):
        """Return the superposed move from ``t_q`` and its arrival."""
        # Stretched to the earliest arrival.
        prof = self.lead if prof is None else prof
        least = self.earliest - t_q
        if least > prof.duration:
            prof = tr._stretched(prof, float(least))
        return prof, max(self.old_end, t_q + prof.duration)

    def superposed(self, t_q, prof):
        """Return the old reference with the move ``prof`` from ``t_q``."""
        return self.old.with_layer(_move_layer(t_q, prof, self.delta))

    def arrival(self, t_q):
        """Return :meth:`fitted`'s arrival, without stretching."""
        least = self.earliest - t_q
        return max(self.old_end, t_q + (
            float(least) if least > self.lead.duration
            else self.lead.duration))

    def _queue(self):
        """Return the candidates in line: (arrival, rank, method, t_q, ref)."""
        t_s, old_end, lead = self.t_s, self.old_end, self.lead
        queue = [(self.arrival(t_s), 0, 'immediate', t_s, None)]
        for t_q in self.later:
            queue.append((max(old_end, t_q + lead.duration), 3, 'deferred',
                          t_q, None))
        queue.append((self.arrival(old_end), 4, 'after', old_end, None))
        # The stop's arrival is known only once its move is planned (done
        # above, mostly): it waits in line at the stops' end until its turn.
        queue.append((t_s + max(p.duration for p in self.stopped[1]), 1,
                      'stop', t_s, None))
        # Mostly there is no headroom (the old motion uses its bounds):
        # known now, the entry stays in line but adds nothing (nor stops a
        # batch).
        self.head = _headroom(self.motion, self.delta, self.bounds,
                              self.arrival(old_end))
        queue.append((arrive_floor(t_s, lead, self.earliest), 2, 'headroom',
                      t_s, None))
        queue.sort(key=_in_line)
        return queue

    def _planned(self, queue, arrive, rank, method, t_q):
        """
        Plan a candidate at the head of the line: (move, arrival).

        None if there is nothing to check (no headroom) or if its true
        arrival is later than the next one's: it is then back in line.
        """
        if method in ('immediate', 'deferred'):
            return self.fits.get((method, t_q)) or self.fitted(t_q)
        if method == 'stop':
            ref, arrive = self.stop_move or _stop_move(
                self.old, self.delta, self.t_s, self.earliest, self.bounds,
                self.grid, self.stopped)
        else:
            if self.head is None:
                return None
            ref, arrive = self.fitted(self.t_s, tr.plan(
                self.delta[self.lead_ix], *self.head, **self.grid))
        if queue and arrive > queue[0][0]:
            queue.append((arrive, rank, method, t_q, ref))
            queue.sort(key=_in_line)
            return None
        return ref, arrive

    def _superposed_ok(self, queue, method, t_q, ref):
        """
        Return whether a superposed move keeps the bounds.

        Checked with it, the superposed moves next in line (up to another
        kind): they cost little more together than one.
        """
        if (method, t_q) not in self.checked:
            batch, bound = [(method, t_q, ref)], None
            for key, rank, m, t_p, r in queue:
                if m == 'headroom' and self.head is None:
                    continue
                if m == 'stop' and r is None:
                    # Still at its floor: its arrival tells which of the
                    # moves behind it come before it.
                    if self.stop_move is None:
                        break               # (it could not be planned)
                    bound = (self.stop_move[1], 1)
                    continue
                if (m not in ('immediate', 'deferred')
                        or (bound is not None and (key, rank) >= bound)):
                    break
                if (m, t_p) not in self.checked:
                    if r is None:
                        r = self.fits.get((m, t_p)) or self.fitted(t_p)
                        self.fits[m, t_p] = r
                        r = r[0]
                    batch.append((m, t_p, r))
            oks = self.motion.check([b[1:] for b in batch], self.delta,
                                    self.bounds, self.limits)
            self.checked.update(((m, t_p), v)
                                for (m, t_p, _), v in zip(batch, oks))
        return self.checked[method, t_q]


def arrive_floor(t_s, lead, earliest):
    """Least arrival of a move from ``t_s`` with tighter bounds."""
    return max(t_s + lead.duration, earliest)


def _headroom(motion, delta, bounds, latest=math.inf):
    """
    Bounds the lead joint's move may use on top of the old motion.

    None when there is no room, or when even the room at the switching
    instants would not let the move arrive by ``latest`` (the arrival of
    'after', always feasible): the candidate cannot be chosen then.
    """
    ratio = np.abs(delta) / max(np.max(np.abs(delta)), 1e-300)
    moving = ratio > 0
    if not np.any(moving):
        return None
    # The peaks at the switching instants first: they bound the exact ones
    # from below, so no room there is no room at all, and the move within
    # the exact room is no faster than within this one.  A motion that
    # uses its bounds leaves rounding-level room: a move that would take
    # for ever (the common case, decided without the exact peaks).
    at = np.abs(motion.x[..., 1:5]).max(axis=1)
    room = np.array(bounds) - at
    head = np.min(room[moving] / ratio[moving, None], axis=0)
    if not np.all(head > 0):
        return None
    if (motion.t[0] + tr.duration_floor(np.max(np.abs(delta)), *head)
            > latest):
        return None
    room = np.array(bounds) - _peaks(motion.t, motion.x)    # (J, 4)
    head = np.min(room[moving] / ratio[moving, None], axis=0)
    return tuple(head) if np.all(head > 0) else None


def replay(base, goals, ts, bounds, limits=None, quantize=False,
           offset=0.0):
    """
    Rebuild the reference from goals accepted at known samples (offline).

    Parameters
    ----------
    base : MultiJointReference
        The planned reference (the node's ``moves``).
    goals : sequence of (int, Goal)
        Switch sample (relative to the reference's start) and goal, in
        order of acceptance.
    ts : float
        Control period [s].
    bounds, limits, quantize
        As :func:`plan_goal`.
    offset : float
        Goal k switches at ``k Ts + offset`` [s]: trajectory_node puts the
        switch on the grid where the input acts (its actuation_delay).

    Returns
    -------
    (GoalReference, list of GoalPlan)

    """
    ref = GoalReference(base)
    plans = []
    for k, goal in goals:
        plan = plan_goal(ref, goal, k * ts + offset, bounds, limits, ts=ts,
                         quantize=quantize)
        ref = plan.reference
        plans.append(plan)
    return ref, plans


@dataclass
class GoalRecord:
    """
    One goal's life: accepted or rejected, then executing and done.

    Times are on the reference's time base [s]; ``switch`` is where the
    reference starts to differ, ``end`` the planned arrival at the last
    point.  ``state`` is one of :data:`STATES`.
    """

    goal_id: bytes
    received: int                   # ROS time of acceptance/rejection [ns]
    state: str
    reason: str = ''
    switch: float = math.nan
    begin: float = math.nan
    end: float = math.nan
    method: str = ''


#: The states a goal goes through; the last four are final.
STATES = ('accepted', 'executing', 'succeeded', 'preempted', 'aborted',
          'rejected')
ACTIVE = ('accepted', 'executing')


class GoalTracker:
    """
    The goals' state machine, with a bounded history.

    accepted -> executing (the reference reaches ``switch``) -> succeeded
    (it reaches ``end``); an accepted or executing goal becomes
    preempted when a newer one is accepted before its end, aborted on a
    reset.  Rejected goals are recorded too.  At most ``history`` goals
    are kept (the oldest final ones are dropped first).
    """

    def __init__(self, history=32):
        self.history = int(history)
        self.records = []

    def known(self, goal_id):
        """Whether a goal with this id is in the history."""
        return any(r.goal_id == goal_id for r in self.records)

    def _add(self, rec):
        self.records.append(rec)
        while len(self.records) > self.history:
            final = [r for r in self.records if r.state not in ACTIVE]
            self.records.remove(final[0] if final else self.records[0])
        return rec

    def reject(self, goal_id, received, reason):
        """Record a rejected goal; return the changed records."""
        return [self._add(GoalRecord(goal_id, received, 'rejected',
                                     reason))]

    def accept(self, goal_id, received, plan):
        """Record an accepted goal (a :class:`GoalPlan`); preempt others."""
        changed = []
        for rec in self.records:
            if rec.state in ACTIVE:
                rec.state = 'preempted'
                rec.reason = 'replaced by %s' % uuid_text(goal_id)
                changed.append(rec)
        changed.append(self._add(GoalRecord(
            goal_id, received, 'accepted', switch=plan.switch,
            begin=plan.begin, end=plan.end, method=plan.method)))
        return changed

    def advance(self, t):
        """Move the states to reference time ``t``; return the changed records."""
        changed = []
        for rec in self.records:
            if rec.state == 'accepted' and t >= rec.switch:
                rec.state = 'executing'
                changed.append(rec)
            if rec.state == 'executing' and t >= rec.end:
                rec.state = 'succeeded'
                if rec not in changed:
                    changed.append(rec)
        return changed

    def abort(self, reason):
        """Abort every active goal (a reset); return the changed records."""
        changed = []
        for rec in self.records:
            if rec.state in ACTIVE:
                rec.state = 'aborted'
                rec.reason = reason
                changed.append(rec)
        return changed


def uuid_text(goal_id):
    """Return a goal id (16 bytes) as UUID text."""
    return str(uuid.UUID(bytes=bytes(goal_id)))
