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
Summaries of the continuous-time error e(t) on the fine grid.

The fine grid is ``t = k Ts + i h`` with ``h = Ts / N``; index ``k N + i``.
On-sample points are ``i = 0``, intersample points ``i = 1 ... N-1``.
"""

import math

import numpy as np

from .errors import ConfigurationError

__all__ = ['Envelope', 'PHASES', 'PHASE_REL_TOL', 'RunningSummary', 'classify_phases', 'rms',
           'summarize']

PHASES = ('acceleration', 'constant_velocity', 'settling')

#: Relative magnitude below which r' or r'' counts as zero (phases).
PHASE_REL_TOL = 1e-9


def classify_phases(velocity, acceleration, rel_tol=PHASE_REL_TOL):
    """
    Label each fine-grid point by the phase of the exact reference.

    ``0`` acceleration (r'' != 0), ``1`` constant velocity (r'' = 0,
    r' != 0), ``2`` settling (r' = r'' = 0).  "Zero" is relative to the
    largest magnitude in the run (``rel_tol``), so rounding-level values in
    a constant phase count as zero.

    Parameters
    ----------
    velocity, acceleration : ndarray, shape (J, M)
        ``r'(t)`` and ``r''(t)`` on the fine grid.
    rel_tol : float
        Relative threshold below which a value counts as zero.

    Returns
    -------
    labels : ndarray of int8, shape (J, M)

    """
    v = np.atleast_2d(np.abs(np.asarray(velocity, dtype=float)))
    a = np.atleast_2d(np.abs(np.asarray(acceleration, dtype=float)))
    vtol = rel_tol * max(float(v.max(initial=0.0)), 1e-300)
    atol = rel_tol * max(float(a.max(initial=0.0)), 1e-300)
    labels = np.full(v.shape, 2, dtype=np.int8)
    labels[v > vtol] = 1
    labels[a > atol] = 0
    return labels


def rms(x):
    """Root mean square over all entries (nan for an empty array)."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _max_abs(x):
    """Largest magnitude (nan for an empty array)."""
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x))) if x.size else math.nan


def summarize(t_fine, e_fine, substeps, labels=None):
    """
    RMS and max of e(t), on-sample and intersample, and per phase.

    Parameters
    ----------
    t_fine : ndarray, shape (M,)
        Fine-grid times [s], M a multiple of ``substeps``.
    e_fine : ndarray, shape (J, M) or (M,)
        Continuous-time error ``r(t) - y(t)`` [unit].
    substeps : int
        Fine points per control period N.
    labels : ndarray, shape (J, M), optional
        Phase of every point (:func:`classify_phases`).

    Returns
    -------
    dict
        Per joint: ``rms``, ``max``, ``rms_on_sample``, ``rms_intersample``,
        ``max_on_sample``, ``max_intersample`` and ``rms_<phase>``; over
        all joints ``rms``, ``max``, ``rms_on_sample`` and
        ``rms_intersample`` under ``'all'``.  With one point per period
        there are no intersample points: their entries are nan.

    """
    e = np.atleast_2d(np.asarray(e_fine, dtype=float))
    t = np.asarray(t_fine, dtype=float)
    if e.shape[-1] != t.size or t.size % substeps:
        raise ConfigurationError(
            'e_fine must have shape (J, M) with M = len(t_fine),'
            ' a multiple of substeps')
    on = np.zeros(t.size, dtype=bool)
    on[::substeps] = True
    out = {'joints': []}
    if labels is not None:
        labels = np.broadcast_to(np.atleast_2d(labels), e.shape)
    for j in range(e.shape[0]):
        ej = e[j]
        row = {'rms': rms(ej), 'max': _max_abs(ej),
               'rms_on_sample': rms(ej[on]),
               'rms_intersample': rms(ej[~on]),
               'max_on_sample': _max_abs(ej[on]),
               'max_intersample': _max_abs(ej[~on])}
        if labels is not None:
            for code, name in enumerate(PHASES):
                row['rms_' + name] = rms(ej[labels[j] == code])
        out['joints'].append(row)
    flat = {'rms': rms(e), 'max': _max_abs(e),
            'rms_on_sample': rms(e[:, on]),
            'rms_intersample': rms(e[:, ~on])}
    out['all'] = flat
    return out


# -- incremental summary ------------------------------------------------------

# Columns of the running sums: all points, on-sample, intersample, then one
# per phase (in the order of PHASES).
_ALL, _ON, _INTER, _PHASE0 = 0, 1, 2, 3


class RunningSummary:
    """
    The :func:`summarize` dict of a run, fed one control period at a time.

    Memory and cost per period are O(J N) for the period itself and O(J)
    for the state, whatever the run's length: per joint it keeps the sums
    of e^2 over all points, on-sample (``i = 0``), intersample and per
    reference phase, their counts, and the largest ``|e|`` of each group.
    :meth:`result` returns exactly the dict that :func:`summarize` returns
    for the concatenated periods (same keys, same order, nan for empty
    groups; the values agree to rounding, ~1e-15 relative).

    Accuracy over long runs: each period's sums are taken by numpy
    (pairwise; per phase by ``bincount``) and added to the running sums
    with compensated summation (Knuth's TwoSum), so the running sums carry
    an error of about one rounding of the total, independent of the number
    of periods (plain ``+=`` can lose ~``eps * periods`` relative, 1e-10
    after an hour at 200 Hz).

    Non-finite input (nan, inf) is refused with ``ValueError`` and leaves
    the state untouched, so one bad period can never poison a run.

    Phases.  Give each period's ``labels`` (from :func:`classify_phases`),
    or ``velocity`` and ``acceleration`` to classify here.  "Zero" is
    relative (``rel_tol``) to a scale: pass ``scales=(v, a)`` -- e.g. the
    planner's velocity and acceleration limits, or the run's largest
    ``|r'|`` and ``|r''|`` -- and the labels equal those of
    :func:`classify_phases` over the whole run whenever ``scales`` equals
    the run's largest magnitudes.  Without ``scales`` the largest
    magnitudes seen so far are used, which can differ from the whole-run
    classification only at points whose ``|r'|`` or ``|r''|`` is below
    ``rel_tol`` times the run's maximum but above it times the maximum so
    far (e.g. rounding noise before the first motion is settling either
    way, but a tiny real velocity before the first large one is not).
    A summary gets phase entries only if every period had phases.

    Parameters
    ----------
    substeps : int
        Fine points per control period N (every update has a multiple of
        N points, period-aligned: point 0 of each period is on-sample).
    scales : (float, float), optional
        Reference velocity and acceleration magnitudes for the phase
        thresholds.
    rel_tol : float
        As in :func:`classify_phases`.

    """

    def __init__(self, substeps, scales=None, rel_tol=PHASE_REL_TOL):
        substeps = int(substeps)
        if substeps < 1:
            raise ValueError('substeps must be >= 1')
        self.substeps = substeps
        self.rel_tol = float(rel_tol)
        if scales is not None:
            scales = tuple(float(x) for x in scales)
            if len(scales) != 2 or not all(math.isfinite(x) and x >= 0
                                           for x in scales):
                raise ValueError('scales must be two finite values >= 0')
        self._fixed_scales = scales is not None
        self._scales = list(scales) if scales is not None else [0.0, 0.0]
        self.periods = 0
        self._j = None
        self._phases = None        # None until the first update

    def _start(self, j):
        self._j = j
        cols = _PHASE0 + len(PHASES)
        self._sum = np.zeros((j, cols))
        self._comp = np.zeros((j, cols))     # compensation (TwoSum errors)
        self._parts = np.zeros((j, cols))
        self._phase_count = np.zeros((j, len(PHASES)), dtype=np.int64)
        self._max = np.zeros((3, j))         # all, on, inter (|e| >= 0)
        self._offsets = (len(PHASES) * np.arange(j))[:, None]

    def _labels(self, shape, labels, velocity, acceleration):
        """Phase codes of the points, the scales to commit, or raise."""
        if labels is not None:
            lab = np.asarray(labels)
            if lab.shape != shape:
                lab = np.broadcast_to(np.atleast_2d(lab), shape)
            if lab.size and (lab.min() < 0 or lab.max() >= len(PHASES)):
                raise ValueError('labels must be in 0 ... %d'
                                 % (len(PHASES) - 1))
            return lab, None
        if velocity is None and acceleration is None:
            return None, None
        if velocity is None or acceleration is None:
            raise ValueError('give both velocity and acceleration')
        v = np.abs(np.asarray(velocity, dtype=float))
        a = np.abs(np.asarray(acceleration, dtype=float))
        if v.ndim == 1:
            v, a = v.reshape(1, -1), a.reshape(1, -1)
        if v.shape != shape or a.shape != shape:
            raise ValueError('velocity and acceleration must have the shape'
                             ' of e, %s' % (shape,))
        vm, am = float(v.max()), float(a.max())     # nan propagates
        if not (math.isfinite(vm) and math.isfinite(am)):
            raise ValueError('velocity and acceleration must be finite')
        vs, as_ = self._scales
        if not self._fixed_scales:
            vs, as_ = max(vs, vm), max(as_, am)
        vtol = self.rel_tol * max(vs, 1e-300)
        atol = self.rel_tol * max(as_, 1e-300)
        # As classify_phases: 0 where |r''| > atol, else 1 where
        # |r'| > vtol, else 2.
        lab = np.where(a > atol, 0, 2 - (v > vtol))
        return lab, [vs, as_]

    def update(self, e, labels=None, velocity=None, acceleration=None):
        """
        Add one period (or several consecutive whole periods).

        Parameters
        ----------
        e : ndarray, shape (J, N m) or (N m,)
            e(t) on the fine grid of m >= 1 whole periods.
        labels : ndarray, shape (J, N m), optional
            Phase of every point.
        velocity, acceleration : ndarray, shape (J, N m), optional
            ``r'`` and ``r''`` to classify (instead of ``labels``).

        Raises
        ------
        ValueError
            Wrong shape, non-finite values, bad labels, a joint count
            different from earlier periods, or phases given for some
            periods but not others.  The state is then unchanged.

        """
        e, e2, s_all, lab, scales = self._checked(e, labels, velocity,
                                                  acceleration)
        # -- accepted: from here on nothing raises ----------------------------
        j, n = e.shape[0], self.substeps
        if self._j is None:
            self._start(j)
        self._phases = lab is not None
        if scales is not None:
            self._scales = scales
        m = e.shape[1] // n
        self._add_squares(e2, s_all, lab, j, m)
        self._add_peaks(np.abs(e).reshape(j, m, n))
        self.periods += m

    def _checked(self, e, labels, velocity, acceleration):
        """Check an update's arguments; e, e^2, its row sums, phases."""
        e = np.asarray(e, dtype=float)
        if e.ndim == 1:
            e = e.reshape(1, -1)
        n = self.substeps
        if e.ndim != 2 or e.shape[1] == 0 or e.shape[1] % n:
            raise ValueError('e must have shape (J, N m) with N = %d' % n)
        j = e.shape[0]
        if self._j is not None and j != self._j:
            raise ValueError('e has %d joints, earlier periods %d'
                             % (j, self._j))
        e2 = e * e
        s_all = e2.sum(axis=1)
        # nan and inf reach the sum; a finite e whose square overflows is
        # kept, as summarize() keeps it.
        if not np.isfinite(s_all).all() and not np.isfinite(e).all():
            raise ValueError('e contains non-finite values')
        lab, scales = self._labels(e.shape, labels, velocity, acceleration)
        has = lab is not None
        if self._phases is not None and has != self._phases:
            raise ValueError('phases must be given for every period or none')
        return e, e2, s_all, lab, scales

    def _add_squares(self, e2, s_all, lab, j, m):
        """Add the sums of e^2 (all, on-sample, intersample, per phase)."""
        n = self.substeps
        grid = e2.reshape(j, m, n)
        parts = self._parts
        parts[:, _ALL] = s_all
        parts[:, _ON] = grid[:, :, 0].sum(axis=1)
        parts[:, _INTER] = grid[:, :, 1:].sum(axis=(1, 2))
        if lab is not None:
            idx = (lab + self._offsets).ravel()
            size = j * len(PHASES)
            parts[:, _PHASE0:] = np.bincount(
                idx, weights=e2.ravel(), minlength=size).reshape(j, -1)
            self._phase_count += np.bincount(
                idx, minlength=size).reshape(j, -1)
        # Knuth's TwoSum: the rounding error of each addition is kept in
        # _comp and added back in result().
        s = self._sum
        t = s + parts
        z = t - s
        self._comp += (s - (t - z)) + (parts - z)
        self._sum = t

    def _add_peaks(self, ae):
        """Add the largest |e| (all, on-sample, intersample); ae (J, m, N)."""
        mx = self._max
        on = ae[:, :, 0].max(axis=1)
        np.maximum(mx[1], on, out=mx[1])
        if self.substeps > 1:
            inter = ae[:, :, 1:].max(axis=(1, 2))
            np.maximum(mx[2], inter, out=mx[2])
            np.maximum(mx[0], np.maximum(on, inter), out=mx[0])
        else:
            np.maximum(mx[0], on, out=mx[0])

    def result(self):
        """
        Return the :func:`summarize` dict of everything added so far.

        Before the first update there are no joints: ``'joints'`` is empty
        and every entry of ``'all'`` is nan.
        """
        nan = math.nan
        if self._j is None:
            return {'joints': [], 'all': {'rms': nan, 'max': nan,
                                          'rms_on_sample': nan,
                                          'rms_intersample': nan}}
        n, k, j = self.substeps, self.periods, self._j
        total = self._sum + self._comp
        counts = (k * n, k, k * (n - 1))

        def root_mean(s, c):
            return float(np.sqrt(s / c)) if c else nan

        out = {'joints': []}
        for jj in range(j):
            mx = self._max[:, jj]
            row = {'rms': root_mean(total[jj, _ALL], counts[0]),
                   'max': float(mx[0]),
                   'rms_on_sample': root_mean(total[jj, _ON], counts[1]),
                   'rms_intersample': root_mean(total[jj, _INTER],
                                                counts[2]),
                   'max_on_sample': float(mx[1]),
                   'max_intersample': float(mx[2]) if n > 1 else nan}
            if self._phases:
                for code, name in enumerate(PHASES):
                    row['rms_' + name] = root_mean(
                        total[jj, _PHASE0 + code],
                        int(self._phase_count[jj, code]))
            out['joints'].append(row)
        out['all'] = {
            'rms': root_mean(_fsum(total[:, _ALL]), j * counts[0]),
            'max': float(self._max[0].max()),
            'rms_on_sample': root_mean(_fsum(total[:, _ON]), j * counts[1]),
            'rms_intersample': root_mean(_fsum(total[:, _INTER]),
                                         j * counts[2])}
        return out


def _fsum(x):
    """Exactly rounded sum of a 1-D array (math.fsum)."""
    return math.fsum(float(v) for v in x)


class Envelope:
    """
    A bounded min/max envelope of e(t), for plotting runs of any length.

    Each period adds one bucket per joint (its time span, min and max of
    e, and the phase of its first point).  When ``capacity`` buckets are
    held, neighbours are merged in pairs, so memory is fixed and the cost
    per period O(1) amortised, whatever the run length; the envelope of a
    long run has ``capacity / 2 .. capacity`` buckets.

    Parameters
    ----------
    n_joints : int
    capacity : int
        Buckets kept at most (even, >= 2).

    """

    def __init__(self, n_joints, capacity=20000):
        self.n_joints = int(n_joints)
        self.capacity = max(2, int(capacity) // 2 * 2)
        self.t = np.zeros((self.capacity, 2))
        self.lo = np.zeros((self.capacity, self.n_joints))
        self.hi = np.zeros((self.capacity, self.n_joints))
        self.phase = np.zeros((self.capacity,), dtype=np.int8)
        self.size = 0
        self.span = 1                 # periods per bucket
        self._open = 0                # periods in the last, open bucket

    def add(self, t0, t1, e, phase=2):
        """
        Add one period: times ``[t0, t1]`` [s], e shape (J, N).

        Raises ``ValueError`` on non-finite values.
        """
        e = np.asarray(e, dtype=float)
        if not np.all(np.isfinite(e)):
            raise ValueError('e contains non-finite values')
        lo, hi = e.min(axis=-1), e.max(axis=-1)
        if self._open and self._open < self.span:
            i = self.size - 1
            self.t[i, 1] = t1
            np.minimum(self.lo[i], lo, out=self.lo[i])
            np.maximum(self.hi[i], hi, out=self.hi[i])
            self._open += 1
            return
        if self.size == self.capacity:
            self._halve()
            self.add(t0, t1, e, phase)
            return
        i = self.size
        self.t[i] = (t0, t1)
        self.lo[i], self.hi[i] = lo, hi
        self.phase[i] = phase
        self.size += 1
        self._open = 1

    def add_periods(self, t0, t1, e, phases):
        """
        Add m consecutive periods at once, as m calls of :meth:`add`.

        ``t0``, ``t1``: (m,) times [s]; ``e``: (J, m, N); ``phases``:
        (m,).  Raises ``ValueError`` on non-finite values (nothing added).
        """
        e = np.asarray(e, dtype=float)
        if not np.all(np.isfinite(e)):
            raise ValueError('e contains non-finite values')
        lo, hi = e.min(axis=-1).T, e.max(axis=-1).T        # (m, J)
        m, p = len(lo), 0
        while p < m:
            if self._open and self._open < self.span:
                # Into the open bucket, as far as it has room.
                q = min(m - p, self.span - self._open)
                i = self.size - 1
                self.t[i, 1] = t1[p + q - 1]
                np.minimum(self.lo[i], lo[p:p + q].min(axis=0),
                           out=self.lo[i])
                np.maximum(self.hi[i], hi[p:p + q].max(axis=0),
                           out=self.hi[i])
                self._open += q
                p += q
                continue
            if self.size == self.capacity:
                self._halve()
                continue
            # New buckets of ``span`` periods each, as many as fit.
            s = self.span
            g = min(-(-(m - p) // s), self.capacity - self.size)
            take = min(m - p, g * s)
            first = np.arange(p, p + take, s)
            last = np.minimum(first + s, p + take) - 1
            i = self.size
            self.t[i:i + g, 0] = np.asarray(t0)[first]
            self.t[i:i + g, 1] = np.asarray(t1)[last]
            self.lo[i:i + g] = np.minimum.reduceat(lo[p:p + take],
                                                   first - p)
            self.hi[i:i + g] = np.maximum.reduceat(hi[p:p + take],
                                                   first - p)
            self.phase[i:i + g] = np.asarray(phases)[first]
            self.size += g
            self._open = take - (g - 1) * s
            p += take

    def _halve(self):
        n = self.size // 2
        self.t[:n, 0] = self.t[0:2 * n:2, 0]
        self.t[:n, 1] = self.t[1:2 * n:2, 1]
        self.lo[:n] = np.minimum(self.lo[0:2 * n:2], self.lo[1:2 * n:2])
        self.hi[:n] = np.maximum(self.hi[0:2 * n:2], self.hi[1:2 * n:2])
        self.phase[:n] = self.phase[0:2 * n:2]
        self.size = n
        self.span *= 2
        self._open = self.span        # the last bucket is full

    def curves(self):
        """
        Return a polyline through the envelope, for a plot.

        Returns
        -------
        t : ndarray, shape (2 S,)
        e : ndarray, shape (J, 2 S)
            Min at a bucket's start, max at its end.
        phase : ndarray, shape (2 S,)

        """
        s = self.size
        t = self.t[:s].reshape(-1)
        e = np.stack([self.lo[:s], self.hi[:s]], axis=1).reshape(
            2 * s, self.n_joints).T
        return t, e, np.repeat(self.phase[:s], 2)
