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
ILC trials on a live loop: the maths of ``tuner --realtime``.

On a machine nothing is reset between trials.  A trial is the move sent
to trajectory_node as a goal once the loop is settled at the trial's
start; trajectory_node reports the goal's switch sample ``k_s``, and the
trial's error is the window of samples ``k_s - pre ... k_s - pre + M - 1``
(:func:`plan_trial` gives M and the offline twin of that window: the
same move from rest, switching at sample ``pre``, which the model-based
gradient and the lockstep comparison are computed on).

What is here, all pure numpy:

* :func:`plan_trial`: the trial's goal, window and offline twin;
* :func:`window`, :func:`sample_error`, :func:`fine_error`: alignment of
  what arrived (per sample index) on the window, with the samples that
  never came counted;
* :func:`settled`: the settling test before a trial;
* :func:`trust_region`: the per-trial bound on the step of theta;
* :func:`injection_sizes`, :func:`injection_error`: the data-driven
  gradient from trials on the move (below);
* :func:`counter_increase`: missed samples and limit hits from two
  ``/diagnostics`` snapshots;
* :func:`jump_bound`: the RMS beyond which a trial jumped (repeated, not
  learned from);
* :func:`predicted_effort`, :func:`effort_scale`: a trial's peak effort on
  the nominal model, and the share of a step that keeps it within a limit.

The data-driven gradient in real time.  The lockstep tuner's injection
trial runs the feedforward of one basis function (theta = unit vector)
while the feedback sees the reference at rest, so the error is
``-G e_b``.  A machine's loop has one reference for both, but the loop is
linear: the trial with ``theta + alpha e_b`` minus the trial with
``theta`` is ``-alpha G e_b``, the same column, measured on the move
itself and with an injection of the size the machine runs anyway
(``alpha`` is a fraction of the feedforward's own effect, so efforts stay
within what the nominal feedforward needs).
"""

from dataclasses import dataclass, replace
import math

import numpy as np

from . import goals as gl
from .errors import ConfigurationError
from .loop import run_method
from .plant import PlantOptions

__all__ = ['DIAGNOSTIC_LIMITS', 'DIAGNOSTIC_MISSES', 'JUMP_FACTOR', 'PRE',
           'TAIL', 'TrialPlan', 'counter_increase', 'effort_scale',
           'fine_error', 'injection_error', 'injection_sizes', 'jump_bound',
           'plan_trial', 'predicted_effort', 'rms', 'sample_error',
           'settled', 'trust_region', 'window']

#: Samples of the window before the switch: a multiple of
#: trajectory_node's ``goal_frame`` (4), so mr's lifted frames sit where
#: they sit in the offline twin.
PRE = 8
#: Samples kept after the planned arrival: the settling the error of a
#: trial includes.
TAIL = 60

#: ``/diagnostics`` counters that count samples a trial did not run as
#: planned: a node's ``missed`` (deadlines) and the real-time plant's
#: ``commands_late`` (an input that acted after its instant).
DIAGNOSTIC_MISSES = ('missed', 'commands_late')
#: A trial whose RMS error exceeds this factor times what the trial before
#: it and the step between them allow (:func:`jump_bound`) jumped.
JUMP_FACTOR = 2.0
#: Counters that say a limit was hit: feedback_node's ``clamped`` (u at
#: ``max_effort``) and ``non_finite``.
DIAGNOSTIC_LIMITS = ('clamped', 'non_finite')


@dataclass(frozen=True)
class TrialPlan:
    """
    One trial: its goal, its window, and the window's offline twin.

    Attributes
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The experiment with ``samples`` = M, the window's length.
    reference : GoalReference
        The twin's reference: at rest, the move switching at ``pre``.
    goal : Goal
        The move as a goal (absolute targets).
    start : ndarray, shape (J,)
        Where a trial starts (and its move ends).
    pre : int
        Samples of the window before the switch.

    """

    setup: object
    reference: object
    goal: object
    start: np.ndarray
    pre: int

    @property
    def samples(self):
        """Return M, the samples of the window."""
        return self.setup.samples


def plan_trial(setup, pre=PRE, tail=TAIL):
    """
    Return the :class:`TrialPlan` of ``setup``'s move list as one goal.

    The moves become the goal's points, visited in turn from rest to rest
    (a goal has no dwell: ``dwell``, ``start_delay`` and ``repeat`` of the
    move list are not used); the trial starts and ends at ``setup.start``
    when the moves sum to zero.
    """
    if pre < 0 or tail < 0:
        raise ConfigurationError('pre and tail must be >= 0')
    jj = setup.n_joints
    scale = np.array(setup.scale or (1.0,) * jj)
    start = np.array(setup.start or (0.0,) * jj)
    moves = np.asarray(setup.move['moves'], dtype=float)
    points = start + np.cumsum(moves)[:, None] * scale[None, :]
    goal = gl.Goal(points, np.zeros(len(points)))
    bounds = tuple(setup.move[k] for k in 'vajd')
    ref, plans = gl.replay(setup.rest_reference, [(pre, goal)], setup.ts,
                           bounds, offset=setup.compensation)
    samples = int(math.ceil(plans[0].end / setup.ts - 1e-9)) + int(tail)
    return TrialPlan(replace(setup, samples=samples), ref, goal, start,
                     int(pre))


def window(rows, first, length, shape):
    """
    Stack per-sample rows on the window ``first ... first + length - 1``.

    Parameters
    ----------
    rows : dict
        Sample index -> array of ``shape``.
    first, length : int
        First sample index and number of samples of the window.
    shape : tuple
        Shape of one row.

    Returns
    -------
    values : ndarray, shape (length,) + shape
        NaN where a sample never came.
    missing : int
        Samples of the window that never came.

    """
    out = np.full((int(length),) + tuple(shape), np.nan)
    missing = 0
    for i in range(int(length)):
        row = rows.get(int(first) + i)
        if row is None:
            missing += 1
        else:
            out[i] = row
    return out, missing


def sample_error(r_rows, y_rows, first, length, joints):
    """
    On-sample error ``e[k] = r[k] - y[k]`` of the window, joints concatenated.

    Returns ``(e, missing)``: e has shape (J * M,) as
    :func:`ff_snap_ros.core.ilc.trial_error` lays it out, NaN where r or y
    is missing; missing counts the samples that lack either.
    """
    r, _ = window(r_rows, first, length, (joints,))
    y, _ = window(y_rows, first, length, (joints,))
    e = r - y
    missing = int(np.sum(np.any(~np.isfinite(e), axis=1)))
    return e.T.reshape(-1), missing


def fine_error(rows, first, length, substeps, joints):
    """
    Fine-grid error e(t) of the window, joints concatenated.

    ``rows``: sample index -> (N, J) e(t) of that period (logger_node's
    ``tracking_error``).  Returns ``(e, missing)`` with e of shape
    (J * M * N,), period k's points at ``k N ... k N + N - 1`` of each
    joint.
    """
    e, missing = window(rows, first, length, (substeps, joints))
    return np.transpose(e, (2, 0, 1)).reshape(-1), missing


def rms(e):
    """Return the RMS of the finite values of ``e`` (NaN if none)."""
    e = np.asarray(e, dtype=float)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else float('nan')


def settled(y, r, r_velocity, ts, error_bound, velocity_bound):
    """
    Return True when the last samples show the loop at rest.

    Parameters
    ----------
    y, r, r_velocity : ndarray, shape (n, J)
        The latest n samples (n >= 2) of y[k], r[k] and r'[k].
    ts : float
        Control period [s].
    error_bound : float
        Bound on the RMS of ``r - y`` over the samples, per joint (an RMS,
        so that measurement noise below it passes).
    velocity_bound : float
        Bound on the mean velocity of y over the samples and on ``|r'|``.

    """
    y, r, rv = (np.asarray(a, dtype=float) for a in (y, r, r_velocity))
    if y.shape[0] < 2 or y.shape != r.shape or not np.all(np.isfinite(y)):
        return False
    e_rms = np.sqrt(np.mean((r - y) ** 2, axis=0))
    v = (y[-1] - y[0]) / ((y.shape[0] - 1) * ts)
    return bool(np.all(e_rms <= error_bound)
                and np.all(np.abs(v) <= velocity_bound)
                and np.all(np.abs(rv) <= velocity_bound))


def trust_region(theta, proposed, gradient, ratio, error=None):
    """
    Bound one trial's step of theta; return ``(theta_next, factor)``.

    The step ``proposed - theta`` is scaled down (its direction kept) so
    that the change it predicts in the error, ``||G dtheta||``, is at most
    ``ratio`` times the larger of the feedforward's present effect on the
    error, ``||G theta||``, and the present error ``||e||`` (which lets a
    tuning start from theta = 0).  ``factor`` is the scale applied (1: the
    step was within the region).
    """
    if not ratio > 0:
        raise ConfigurationError('the trust region ratio must be > 0, got %r'
                                 % (ratio,))
    theta = np.asarray(theta, dtype=float)
    step = np.asarray(proposed, dtype=float) - theta
    g = np.asarray(gradient, dtype=float)
    size = float(np.linalg.norm(g @ step))
    room = float(np.linalg.norm(g @ theta))
    if error is not None:
        room = max(room, float(np.linalg.norm(np.nan_to_num(error))))
    limit = ratio * room
    if size <= limit or size == 0.0:
        return theta + step, 1.0
    factor = limit / size
    return theta + factor * step, factor


def injection_sizes(gradient, theta_reference, joints, bases, fraction):
    """
    Size of each injection, (J, B): ``fraction`` of the feedforward's effect.

    ``alpha[j, b]`` makes the injected basis function change joint j's
    error by ``fraction * ||G_j theta_reference_j||`` as the (model)
    gradient predicts: the same order as the feedforward the machine
    runs, so its efforts stay within the nominal ones.  A column the
    gradient gives no effect raises.
    """
    g = np.asarray(gradient, dtype=float)
    th = np.asarray(theta_reference, dtype=float).reshape(-1)
    m = g.shape[0] // joints
    alpha = np.zeros((joints, bases))
    for j in range(joints):
        rows = slice(j * m, (j + 1) * m)
        cols = slice(j * bases, (j + 1) * bases)
        effect = float(np.linalg.norm(g[rows, cols] @ th[cols]))
        for b in range(bases):
            col = float(np.linalg.norm(g[rows, j * bases + b]))
            if not col > 0 or not effect > 0:
                raise ConfigurationError(
                    'basis %d of joint %d: no effect to size an injection '
                    'by' % (b, j))
            alpha[j, b] = fraction * effect / col
    return alpha


def injection_error(e_base, e_injected, alpha, joints):
    """
    Return the injection trial's error per unit theta, from two trials.

    ``(e_injected - e_base) / alpha_j`` per joint: what
    :func:`ff_snap_ros.core.ilc.model_gradient` expects of its
    ``injection_run`` (``-G e_b``), with ``alpha`` the (J,) sizes of the
    basis function injected.
    """
    d = (np.asarray(e_injected) - np.asarray(e_base)).reshape(joints, -1)
    return (d / np.asarray(alpha, dtype=float).reshape(joints, 1)).reshape(-1)


def counter_increase(before, after, keys):
    """
    Sum the increase of ``keys`` over every node between two snapshots.

    ``before``, ``after``: ``{node: {key: value}}`` (the values of
    ``/diagnostics``, numbers or their text).  A node or key missing from
    either snapshot counts nothing; a counter that went down (a restarted
    node) counts its new value.
    """
    total = 0
    for node, values in after.items():
        old = before.get(node, {})
        for key in keys:
            if key not in values:
                continue
            new = int(float(values[key]))
            prev = int(float(old.get(key, 0)))
            total += new - prev if new >= prev else new
    return total


def jump_bound(e_before, gradient, step, factor=JUMP_FACTOR):
    """
    Return the RMS error beyond which a trial jumped.

    The trial before had the error ``e_before``; the trial runs theta
    changed by ``step``, whose change of the error the (nominal or
    measured) gradient predicts as ``G step``.  Whatever the mismatch of
    the gradient's direction, a linear loop's error then has an RMS of at
    most ``rms(e_before) + rms(G step)`` (the triangle inequality), up to
    the gradient's error in size; ``factor`` times that is a clear jump: a
    trial disturbed by something the missed-sample count did not see, to
    be repeated rather than learned from.
    """
    if not factor > 1.0:
        raise ConfigurationError('the jump factor must be > 1, got %r'
                                 % (factor,))
    g = np.asarray(gradient, dtype=float)
    change = g @ np.asarray(step, dtype=float).reshape(-1)
    return float(factor) * (rms(e_before) + rms(change))


def predicted_effort(plan, differentiator, theta, orders):
    """
    Return the command u (J, M) of a trial with ``theta`` on the nominal model.

    The trial's offline twin (:func:`plan_trial`) with the nominal model
    as the plant, no noise: what the trial's efforts are if the model is
    right.  The loop is linear, so u is affine in theta.
    """
    s = plan.setup
    nominal = replace(s, plant=s.nominal, mass_scale=(), frequency_scale=(),
                      options=PlantOptions())
    theta = np.asarray(theta, dtype=float).reshape(s.n_joints, -1)
    return run_method(nominal, differentiator, theta=theta, orders=orders,
                      reference=plan.reference).u


def effort_scale(u_from, u_to, limit):
    """
    Return the share of a step that keeps the peak effort within ``limit``.

    The largest s in [0, 1] with ``max|u_from + s (u_to - u_from)| <=
    limit``, or None if ``u_from`` itself exceeds it.  ``u_from``,
    ``u_to``: the efforts of two thetas (the command is affine in theta,
    :func:`predicted_effort`).
    """
    a = np.asarray(u_from, dtype=float).reshape(-1)
    d = np.asarray(u_to, dtype=float).reshape(-1) - a
    if np.any(np.abs(a) > limit):
        return None
    with np.errstate(divide='ignore', invalid='ignore'):
        room = np.where(d > 0, (limit - a) / d,
                        np.where(d < 0, (limit + a) / -d, np.inf))
    return float(min(1.0, np.min(room))) if room.size else 1.0
