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

The profile is the symmetric 15-segment profile of Lambrechts, Boerlage and
Steinbuch (2005): snap is piecewise constant in ``{+d, 0, -d}``, jerk is
continuous, so ``r(t)`` is C^3.  Its shape is fixed by four phase durations

* ``t1``: constant snap,   * ``t2``: constant jerk,
* ``t3``: constant acceleration,   * ``t4``: constant velocity,

arranged as ``t1 t2 t1 t3 t1 t2 t1 t4 t1 t2 t1 t3 t1 t2 t1``, for a total
time ``8 t1 + 4 t2 + 2 t3 + t4``.

Planning (:func:`plan`) is greedy in the order make4 uses: ``t1`` as long as
the distance and the jerk, acceleration and velocity bounds allow, then
``t2`` for that ``t1``, then ``t3``, then ``t4`` for the remaining
distance.  A bound that the distance does not let the profile reach gives a
zero-length phase.  With ``ts`` and ``quantize=True`` every phase is then
rounded *up* to a whole number of samples and the snap level lowered to
``d' = p / f(t1..t4)``, where ``f`` is the distance per unit snap, so the
end position stays exact.  Because ``f``, ``f/t1``, ``f/(t1(t1+t2))`` and
``f/(t1(t1+t2)(2t1+t2+t3))`` all grow with every phase, the peak jerk,
acceleration and velocity of the quantised profile never exceed those of
the unquantised one: every bound still holds.

Evaluation (:meth:`Profile.evaluate`) is a closed-form piecewise polynomial
(a quartic per segment, Horner form), vectorised over any array of times.
Before the start the profile is at rest at 0; after the end it holds ``p``.
At a switching instant it is right-continuous: the snap sampled exactly at
a switch is the new segment's (see ``_nudged``).
"""

from dataclasses import dataclass, field
import math

import numpy as np
from scipy.optimize import brentq

from .checks import integer, number, per_joint

__all__ = ['MultiJointReference', 'Profile', 'Sequence', 'plan',
           'plan_joints', 'plan_sequence']

_SIGNS = np.array([1, 0, -1, 0, -1, 0, 1, 0, -1, 0, 1, 0, 1, 0, -1], float)
_PHASE_OF_SEGMENT = [0, 1, 0, 2, 0, 1, 0, 3, 0, 1, 0, 2, 0, 1, 0]
ORDER = 4  # derivatives returned: r, r', r'', r''', r''''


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


def _evaluate(starts, table, t):
    """
    Evaluate a piece table: the quartic of each time's piece (Horner).

    ``starts`` (P,) are the piece start times, the first ``-inf``;
    ``table`` (P, 5) holds each piece's ``[p0, v0, a0, j0, snap]`` at its
    start.  Returns ``[r, r', r'', r''', r'''']``, shape ``t.shape + (5,)``.
    """
    t = np.asarray(t, dtype=float)
    idx = np.searchsorted(starts, _nudged(t), side='right') - 1
    idx = np.maximum(idx, 0)
    c = table[idx]
    tau = np.where(idx > 0, t - starts[idx], 0.0)
    out = np.empty(t.shape + (ORDER + 1,))
    out[..., 4] = c[..., 4]
    out[..., 3] = c[..., 3] + tau * c[..., 4]
    out[..., 2] = c[..., 2] + tau * (c[..., 3] + tau * c[..., 4] / 2)
    out[..., 1] = c[..., 1] + tau * (c[..., 2] + tau * (
        c[..., 3] / 2 + tau * c[..., 4] / 6))
    out[..., 0] = c[..., 0] + tau * (c[..., 1] + tau * (
        c[..., 2] / 2 + tau * (c[..., 3] / 6 + tau * c[..., 4] / 24)))
    return out


def _pieces(start, moves):
    """
    Piece table of moves ``(t0, p0, profile)`` from rest at ``start``.

    One piece per segment of every move, plus a hold piece before the first
    move and after each, so evaluation is one search and one quartic
    whatever the number of moves.
    """
    starts = [-math.inf]
    coef = [[start, 0.0, 0.0, 0.0, 0.0]]
    for t0, pos, prof in moves:
        if prof.duration > 0:
            for s0, c in zip(prof._starts[:-1], prof._coef):
                starts.append(t0 + s0)
                coef.append([pos + c[0], c[1], c[2], c[3], c[4]])
        starts.append(t0 + prof.duration)
        coef.append([pos + prof.distance, 0.0, 0.0, 0.0, 0.0])
    return np.array(starts), np.array(coef)


def _distance_per_snap(t1, t2, t3, t4):
    """Distance of the profile with unit snap and the given phases."""
    return t1 * (t1 + t2) * (2 * t1 + t2 + t3) * (4 * t1 + 2 * t2 + t3 + t4)


def _phases(p, v, a, j, d):
    """Greedy (make4-style) phase durations for a distance p >= 0."""
    if p == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    t1 = min((p / (8 * d)) ** 0.25, j / d, math.sqrt(a / d),
             (v / (2 * d)) ** (1 / 3))
    # t2: jerk plateau, limited by a, v and the distance.
    t2_a = a / (d * t1) - t1
    t2_v = (-3 * t1 + math.sqrt(t1 * t1 + 4 * v / (d * t1))) / 2

    def dist2(t2):
        return 2 * d * t1 * (t1 + t2) * (2 * t1 + t2) ** 2 - p

    t2 = max(0.0, min(t2_a, t2_v))
    if dist2(0.0) >= 0.0:
        t2 = 0.0        # t1 was set by the distance
    elif t2 > 0.0 and dist2(t2) > 0.0:
        t2 = brentq(dist2, 0.0, t2, xtol=1e-300, rtol=4 * np.finfo(float).eps)
    # t3: acceleration plateau, limited by v and the distance.
    acc = d * t1 * (t1 + t2)
    b = 2 * t1 + t2
    t3_v = v / acc - b
    t3_d = (-3 * b + math.sqrt(b * b + 4 * p / acc)) / 2
    t3 = max(0.0, min(t3_v, t3_d))
    # t4: what distance remains, at the peak velocity.
    vel = acc * (b + t3)
    t4 = max(0.0, p / vel - (2 * b + t3))
    # Clean rounding-level phases (relative to the whole motion).
    total = 8 * t1 + 4 * t2 + 2 * t3 + t4
    return tuple(0.0 if tk < 1e-12 * total else tk
                 for tk in (t1, t2, t3, t4))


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
    phases : tuple of float
        ``(t1, t2, t3, t4)`` [s].
    snap : float
        Signed snap level actually used [unit/s^4] (``|snap| <= d``).
    ts : float or None
        Sampling time the phases were quantised to, if any.

    """

    distance: float
    bounds: tuple
    phases: tuple
    snap: float
    ts: float = None
    _starts: np.ndarray = field(repr=False, compare=False, default=None)
    _coef: np.ndarray = field(repr=False, compare=False, default=None)
    _table: tuple = field(repr=False, compare=False, default=None)

    @property
    def duration(self):
        """Total time ``8 t1 + 4 t2 + 2 t3 + t4`` [s]."""
        t1, t2, t3, t4 = self.phases
        return 8 * t1 + 4 * t2 + 2 * t3 + t4

    def segments(self):
        """Segment start times (16, the last is the end) and snap (15)."""
        return self._starts.copy(), _SIGNS * self.snap

    def active_bounds(self):
        """
        Which bounds the profile reaches: dict of name -> bool.

        ``'d'`` is reached when the snap level equals d (unquantised, or
        quantisation did not lower it); ``'j'``, ``'a'``, ``'v'`` when the
        constant-jerk, -acceleration, -velocity phase has non-zero length
        or the peak equals the bound to 1e-9.
        """
        v, a, j, d = self.bounds
        t1, t2, t3, t4 = self.phases
        peaks = self.peaks()
        return {
            'd': bool(t1 > 0 and abs(abs(self.snap) - d) <= 1e-9 * d),
            'j': bool(t2 > 0 or abs(peaks['j'] - j) <= 1e-9 * j),
            'a': bool(t3 > 0 or abs(peaks['a'] - a) <= 1e-9 * a),
            'v': bool(t4 > 0 or abs(peaks['v'] - v) <= 1e-9 * v),
        }

    def peaks(self):
        """Peak |jerk|, |acceleration|, |velocity| in closed form."""
        t1, t2, t3, _ = self.phases
        s = abs(self.snap)
        return {'j': s * t1, 'a': s * t1 * (t1 + t2),
                'v': s * t1 * (t1 + t2) * (2 * t1 + t2 + t3)}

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
        return _evaluate(*self._table, t)


def _build(distance, bounds, phases, snap, ts):
    durations = np.array([phases[i] for i in _PHASE_OF_SEGMENT])
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    coef = np.zeros((15, 5))
    state = np.zeros(4)                     # p, v, a, j at segment start
    for i in range(15):
        s = _SIGNS[i] * snap
        coef[i, :4] = state
        coef[i, 4] = s
        h = durations[i]
        p0, v0, a0, j0 = state
        state = np.array([
            p0 + h * (v0 + h * (a0 / 2 + h * (j0 / 6 + h * s / 24))),
            v0 + h * (a0 + h * (j0 / 2 + h * s / 6)),
            a0 + h * (j0 + h * s / 2),
            j0 + h * s])
    prof = Profile(distance=float(distance), bounds=bounds, phases=phases,
                   snap=float(snap), ts=ts, _starts=starts, _coef=coef)
    object.__setattr__(prof, '_table', _pieces(0.0, [(0.0, 0.0, prof)]))
    return prof


def plan(distance, v, a, j, d, ts=None, quantize=False):
    """
    Plan a snap-limited point-to-point move.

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
        Round every phase up to whole samples and lower the snap level so
        the end position stays exact (module docstring).

    Returns
    -------
    Profile

    Raises
    ------
    ValueError
        A bound is not finite and > 0, the distance is not finite, or
        ``quantize`` without a valid ``ts``.

    """
    try:
        p = float(distance)
    except (TypeError, ValueError):
        raise ValueError('distance must be a number, got %r' % (distance,)) \
            from None
    if not math.isfinite(p):
        raise ValueError('distance must be finite, got %r' % (distance,))
    v, a, j, d = (number(n, x, positive=True) for n, x in
                  (('v', v), ('a', a), ('j', j), ('d', d)))
    if ts is not None:
        ts = number('ts', ts, positive=True)
    elif quantize:
        raise ValueError('ts is required to quantize the phases')
    phases = _phases(abs(p), v, a, j, d)
    if quantize and p != 0.0:
        phases = tuple(math.ceil(tk / ts - 1e-9) * ts for tk in phases)
    f = _distance_per_snap(*phases)
    snap = abs(p) / f if f > 0 else 0.0
    if not quantize:
        snap = min(snap, d)  # rounding: never above the bound
    return _build(p, (v, a, j, d), phases, math.copysign(snap, p), ts)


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
            raise ValueError('start must be finite, got %r' % (start,))
        self.profiles = list(profiles)
        self.dwells = [number('dwell', w, nonnegative=True) for w in dwells]
        if len(self.dwells) != len(self.profiles):
            raise ValueError('dwells must have one entry per move: %d moves, '
                             '%d dwells' % (len(self.profiles),
                                            len(self.dwells)))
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
        self._pieces = _pieces(self.start, list(zip(
            self.move_starts, self.offsets, self.profiles)))

    def move_intervals(self):
        """(start, end) time of every move [s]."""
        return [(s, s + p.duration)
                for s, p in zip(self.move_starts, self.profiles)]

    def evaluate(self, t):
        """
        Exact ``[r, r', r'', r''', r'''']`` at times ``t``, shape (..., 5).

        Vectorised: one ``searchsorted`` over the piece table and a Horner
        evaluation of the quartic of each point's piece.
        """
        return _evaluate(*self._pieces, t)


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
    if np.ndim(dwell) == 0:
        dwells = [dwell] * len(moves)
    else:
        dwells = list(dwell)
        if len(dwells) != len(moves):
            raise ValueError('dwell must be a number or have one entry per '
                             'move (%d), got %d' % (len(moves), len(dwells)))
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
            raise ValueError('at least one joint is required')
        self.duration = max(s.duration for s in self.sequences)

    @property
    def joints(self):
        """Return the number of joints J."""
        return len(self.sequences)

    def evaluate(self, t):
        """Exact states of every joint, shape (J, ..., 5)."""
        return np.stack([s.evaluate(t) for s in self.sequences])

    def move_intervals(self):
        """Union over joints of the (start, end) intervals of every move."""
        return sorted(iv for s in self.sequences for iv in s.move_intervals())


def plan_joints(joints, moves, v, a, j, d, scale=None, start=None, dwell=0.0,
                delay=0.0, repeat=1, ts=None, quantize=False):
    """
    One call for J joints: the same move list, scaled per joint.

    Parameters
    ----------
    joints : int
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

    Returns
    -------
    MultiJointReference

    """
    joints = integer('joints', joints)
    scale = per_joint('scale', scale, joints, 1.0)
    start = per_joint('start', start, joints, 0.0)
    moves = [float(m) for m in moves]
    return MultiJointReference([
        plan_sequence([m * sc for m in moves], v, a, j, d, start=st,
                      dwell=dwell, delay=delay, repeat=repeat, ts=ts,
                      quantize=quantize)
        for sc, st in zip(scale, start)])
