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
Reference baselines from other planners: a jerk-limited profile by Ruckig.

The question "why snap?" is answered by running the same moves with a
jerk-limited (third-order, piecewise-constant jerk) reference of the same
move time, which is what most robot software generates today (Ruckig:
Berscheid and Kroeger, RSS 2021).  :func:`jerk_limited` replaces every move
of a snap-limited :class:`.trajectory.Sequence` by Ruckig's profile of the
same distance, start instant and duration (``minimum_duration``) under the
same velocity, acceleration and jerk bounds; dwells and the start delay are
kept, so the two references differ only inside the moves.

The result is a :class:`PieceReference`: a piece table evaluated by the
same closed form as the snap-limited references (snap zero on every
piece), so the offline loop, the metrics and the phase labels take it
unchanged (``loop.run(setup, ..., reference=...)``).

``ruckig`` is a benchmark and test dependency only: it is imported when
:func:`jerk_limited` is called, never by the package's nodes.
"""

import math

import numpy as np

from .errors import ConfigurationError
from .trajectory import _evaluate, MultiJointReference

__all__ = ['PieceReference', 'jerk_limited', 'ruckig_move']


class PieceReference:
    """
    A C^2 (or smoother) reference given by its piece table.

    Parameters
    ----------
    starts : sequence of float
        Piece start times [s], increasing; before the first the reference
        holds the first piece's position at rest.
    table : array_like, shape (P, 5)
        ``[p0, v0, a0, j0, snap]`` of every piece at its start.
    motion_end : float
        End of the last move [s].
    duration : float
        Length of the reference [s].

    """

    def __init__(self, starts, table, motion_end, duration):
        table = np.asarray(table, dtype=float)
        starts = np.asarray(starts, dtype=float)
        if table.ndim != 2 or table.shape[1] != 5 \
                or starts.shape != (table.shape[0],):
            raise ConfigurationError('a piece table is (P, 5) with P starts')
        if np.any(np.diff(starts) < 0) or not np.all(np.isfinite(table)):
            raise ConfigurationError('piece starts must increase, values be '
                                     'finite')
        rest = np.zeros((1, 5))
        rest[0, 0] = table[0, 0]
        self._starts = np.concatenate([[-math.inf], starts])
        self._table = np.vstack([rest, table])
        self.motion_end = float(motion_end)
        self.duration = float(duration)
        self.end = float(table[-1, 0])

    @property
    def breakpoints(self):
        """Every instant where the jerk or snap may switch [s]."""
        return self._starts[1:].copy()

    def evaluate(self, t):
        """Exact ``[r, r', r'', r''', r'''']`` at ``t``, shape (..., 5)."""
        return _evaluate(self._starts, self._table, t)


def ruckig_move(distance, v, a, j, duration=None):
    """
    Ruckig's jerk-limited rest-to-rest move, as phase durations and jerks.

    Parameters
    ----------
    distance : float
        Signed distance [unit].
    v, a, j : float
        Velocity, acceleration and jerk bounds.
    duration : float, optional
        Move time to stretch to (Ruckig's ``minimum_duration``); default
        Ruckig's time-optimal one.

    Returns
    -------
    durations : ndarray, shape (7,)
        Phase durations [s] (some may be 0).
    jerks : ndarray, shape (7,)
        Jerk of every phase [unit/s^3].

    Raises
    ------
    ConfigurationError
        ruckig is not installed, or it finds no profile.

    """
    try:
        import ruckig
    except ImportError:
        raise ConfigurationError(
            'the jerk-limited baseline needs the ruckig package (a bench '
            'and test dependency: requirements/jazzy.in)') from None
    inp = ruckig.InputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [float(distance)]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [float(v)]
    inp.max_acceleration = [float(a)]
    inp.max_jerk = [float(j)]
    if duration is not None:
        inp.minimum_duration = float(duration)
    traj = ruckig.Trajectory(1)
    result = ruckig.Ruckig(1).calculate(inp, traj)
    if result != ruckig.Result.Working:
        raise ConfigurationError('ruckig found no profile: %s' % result)
    prof = traj.profiles[0][0]
    if prof.brake.duration > 0:
        raise ConfigurationError('a rest-to-rest move needs no brake phase')
    return np.array(prof.t, dtype=float), np.array(prof.j, dtype=float)


def _move_pieces(t0, p0, durations, jerks):
    """Exact piece table of one move: integrate the jerk phases."""
    starts, rows = [], []
    t, state = t0, np.array([p0, 0.0, 0.0])
    for dt, jk in zip(durations, jerks):
        if dt <= 0:
            continue
        starts.append(t)
        rows.append([state[0], state[1], state[2], jk, 0.0])
        p, vel, acc = state
        state = np.array([p + dt * (vel + dt * (acc / 2 + dt * jk / 6)),
                          vel + dt * (acc + dt * jk / 2), acc + dt * jk])
        t += dt
    return starts, rows, t


def jerk_limited(reference, bounds):
    """
    Return the jerk-limited twin of a snap-limited multi-joint reference.

    Parameters
    ----------
    reference : MultiJointReference
        Snap-limited reference (e.g. ``Setup.reference``).
    bounds : tuple of float
        ``(v, a, j)`` for Ruckig (the snap bound has no counterpart).

    Returns
    -------
    MultiJointReference
        Of :class:`PieceReference`, one per joint: every move replaced by
        Ruckig's of the same distance, start and duration; after each move
        the reference rests exactly at the snap-limited one's position.

    """
    v, a, j = (float(b) for b in bounds)
    joints = []
    for seq in reference.sequences:
        starts, rows = [], []
        motion_end = -math.inf
        for t0, p0, prof in zip(seq.move_starts, seq.offsets, seq.profiles):
            dur, jerks = ruckig_move(prof.distance, v, a, j, prof.duration)
            s, r, t_end = _move_pieces(t0, p0, dur, jerks)
            starts += s
            rows += r
            starts.append(t_end)
            rows.append([p0 + prof.distance, 0.0, 0.0, 0.0, 0.0])
            motion_end = t_end
        if not rows:
            starts, rows = [0.0], [[seq.start, 0.0, 0.0, 0.0, 0.0]]
        joints.append(PieceReference(starts, rows, motion_end,
                                     seq.duration))
    return MultiJointReference(joints)
