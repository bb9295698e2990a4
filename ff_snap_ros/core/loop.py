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
The offline sampled-data closed loop of Fig. 1, with no ROS.

It wires the same core objects the ROS nodes use -- the reference
(:mod:`.trajectory`), :class:`.feedforward.FeedforwardStream`,
:class:`.control.Controller` and :class:`.plant.JointPlants` -- in the order
the lockstep ROS loop runs them at every sample k:

1. the plant's measurement ``y[k]`` (``y(k Ts)``, quantised / noisy if so
   configured);
2. the feedforward stream receives the reference sample ``k + preview``
   and yields ``u_ff[k]``;
3. ``u[k] = K (r[k] - y[k]) + u_ff[k]``;
4. the plant holds ``u[k]`` over ``[k Ts + D, (k+1) Ts + D)`` (D: the
   setup's ``actuation_delay``, 0 by default); the true output on the fine
   grid is recorded;
5. ``e(t) = r(t) - y(t)`` against the exact reference on the fine grid.

Because both pipelines call the same objects in the same order, the ROS
loop reproduces these numbers (``test_closed_loop.py``).
"""

from dataclasses import dataclass

import numpy as np

from . import metrics
from .feedforward import DEFAULT_ORDERS, FeedforwardStream, check_orders
from .methods import method as _method
from .ptc import INVERSIONS

__all__ = ['ArrayFeedforward', 'LoopResult', 'reference_samples', 'run',
           'run_method']


@dataclass
class LoopResult:
    """
    Everything one closed-loop run records.

    Attributes
    ----------
    ts : float
        Control period [s].
    substeps : int
        Fine points per period N.
    t : ndarray, shape (K,)
        Sample times [s].
    t_fine : ndarray, shape (K N,)
        Fine-grid times [s].
    r, y, u, u_ff : ndarray, shape (J, K)
        Reference, measured output, command and feedforward per sample.
    r_fine, y_fine, e_fine : ndarray, shape (J, K N)
        Exact reference, true output and error on the fine grid.
    v_fine, a_fine : ndarray, shape (J, K N)
        Exact r' and r'' on the fine grid (phase labels).

    """

    ts: float
    substeps: int
    t: np.ndarray
    t_fine: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    u_ff: np.ndarray
    r_fine: np.ndarray
    y_fine: np.ndarray
    e_fine: np.ndarray
    v_fine: np.ndarray
    a_fine: np.ndarray

    def labels(self):
        """Phase label of every fine point (:func:`.metrics.classify_phases`)."""
        return metrics.classify_phases(self.v_fine, self.a_fine)

    def summary(self):
        """Metrics of e(t) (see :func:`.metrics.summarize`)."""
        return metrics.summarize(self.t_fine, self.e_fine, self.substeps,
                                 self.labels())


def reference_samples(reference, ts, samples, shift=0.0):
    """Evaluate the reference at ``k Ts + shift``: shape (J, samples, 5)."""
    return reference.evaluate(np.arange(samples) * ts + shift)


def fine_times(ts, substeps, samples):
    """Return the fine grid ``k Ts + i Ts / substeps`` [s], (K N,)."""
    return (np.arange(samples)[:, None] * ts
            + np.arange(substeps)[None, :] * (ts / substeps)).reshape(-1)


def run(setup, feedforward=None, ff_shift=0.0, plants=None,
        injection=False, reference=None):
    """
    Run the closed loop once.

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The experiment.
    feedforward : FeedforwardStream or None
        None: feedback only.
    ff_shift : float
        Time shift of the reference the feedforward sees [s] (``Ts/2`` for
        the half-sample baseline), on top of the setup's
        ``compensation``: the feedforward of sample k is computed from
        ``r(k Ts + compensation + ff_shift)``.
    plants : JointPlants, optional
        Simulators to use (default: fresh ones from the setup).
    injection : bool
        The feedforward still sees the setup's reference, but the feedback
        (and e(t)) sees a reference held at the start positions: the trial
        that measures the loop's response to the injected feedforward
        alone (data-driven ILC).
    reference : optional
        Another reference than the setup's (anything with ``evaluate``),
        e.g. the setup's with runtime goals replayed
        (:func:`ff_snap_ros.core.goals.replay`).

    Returns
    -------
    LoopResult

    """
    ts, n, kk = setup.ts, setup.substeps, setup.samples
    jj = setup.n_joints
    plants = plants or setup.make_plants()
    ctrl = setup.make_controller()
    preview = feedforward.preview if feedforward is not None else 0
    planned = setup.reference if reference is None else reference
    ref = setup.rest_reference if injection else planned
    x_ref = reference_samples(ref, ts, kk)
    x_ff = (reference_samples(planned, ts, kk + preview,
                              ff_shift + setup.compensation)
            if feedforward is not None else None)
    t_fine = fine_times(ts, n, kk)
    x_fine = ref.evaluate(t_fine)
    r_fine = x_fine[..., 0]
    y, u, u_ff = (np.zeros((jj, kk)) for _ in range(3))
    y_fine = np.zeros((jj, kk * n))
    released = _Released(feedforward, x_ff)
    for k in range(kk):
        y[:, k] = plants.measure()
        if feedforward is not None:
            u_ff[:, k] = released.value(k)
        u[:, k] = ctrl.step(x_ref[:, k, 0] - y[:, k]) + u_ff[:, k]
        y_fine[:, k * n:(k + 1) * n] = plants.step(u[:, k])
    return LoopResult(ts=ts, substeps=n, t=np.arange(kk) * ts,
                      t_fine=t_fine, r=x_ref[..., 0], y=y, u=u, u_ff=u_ff,
                      r_fine=r_fine, y_fine=y_fine, e_fine=r_fine - y_fine,
                      v_fine=x_fine[..., 1], a_fine=x_fine[..., 2])


class _Released:
    """u_ff[k] of a stream fed ``preview`` samples ahead, as the node does."""

    def __init__(self, feedforward, x_ff):
        self.ff, self.x_ff = feedforward, x_ff
        self.pushed = 0
        self.pending = []          # (first index, values) not yet used up

    def value(self, k):
        """Push the samples up to ``k + preview``; return u_ff[k] (J,)."""
        while self.pushed <= k + self.ff.preview:
            first, vals = self.ff.push(self.x_ff[:, self.pushed])
            self.pushed += 1
            if vals.shape[1]:
                self.pending.append((first, vals.copy()))
        pending = self.pending
        while pending and pending[0][0] + pending[0][1].shape[1] <= k:
            pending.pop(0)
        first, vals = pending[0]
        return vals[:, k - first]


class ArrayFeedforward:
    """
    A feedforward that replays a given sequence (lower bound, tests).

    Same interface as :class:`FeedforwardStream`: no preview; each push
    releases ``u_ff[k]``.

    Parameters
    ----------
    u_ff : ndarray, shape (J, K)

    """

    preview = 0

    def __init__(self, u_ff):
        self.u_ff = np.asarray(u_ff, dtype=float)
        self.received = 0

    def push(self, x):
        """Release the next value, whatever the reference sample."""
        k = self.received
        self.received += 1
        return k, self.u_ff[:, k:k + 1]


def run_method(setup, method, theta=None, orders=DEFAULT_ORDERS,
               injection=False, reference=None):
    """
    Run one of the comparison's methods (:data:`.methods.METHODS`).

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The experiment.
    method : str or Method
        A name in :data:`.methods.METHODS` ('feedback', 'sampled',
        'sampled_half', 'bd', 'mr', or 'ptc': the nominal model's
        inversion, which ignores theta and orders).
    theta : array_like, shape (J, B), optional
        Default: physical theta of the nominal models.
    orders : sequence of int
        Basis derivative orders.
    injection : bool
        Feedback sees the reference at rest (see :func:`run`).
    reference : optional
        Another reference than the setup's (see :func:`run`).

    Returns
    -------
    LoopResult

    """
    m = _method(method)
    orders = check_orders(orders)
    if not m.feedforward:
        return run(setup, None, injection=injection, reference=reference)
    if m.inversion is not None:
        # The inversion integrates its desired state along the reference
        # itself (exact between samples); feedforward_node, which has the
        # samples only, reconstructs the same (test_ptc, to 1e-9).
        planned = setup.reference if reference is None else reference
        ff = INVERSIONS[m.inversion](
            setup.nominal, setup.ts, setup.n_joints, reference=planned,
            shift=m.shift * setup.ts + setup.compensation)
        return run(setup, ff, ff_shift=m.shift * setup.ts,
                   injection=injection, reference=reference)
    theta = setup.theta(orders) if theta is None else theta
    ff = FeedforwardStream(setup.n_joints, setup.ts, theta, orders,
                           m.differentiator)
    return run(setup, ff, ff_shift=m.shift * setup.ts, injection=injection,
               reference=reference)
