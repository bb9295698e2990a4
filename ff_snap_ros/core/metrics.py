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

__all__ = ['PHASES', 'classify_phases', 'rms', 'summarize']

PHASES = ('acceleration', 'constant_velocity', 'settling')


def classify_phases(velocity, acceleration, rel_tol=1e-9):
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
