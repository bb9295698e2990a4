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
4. the plant holds ``u[k]`` over ``[k Ts, (k+1) Ts)``; the true output on
   the fine grid is recorded;
5. ``e(t) = r(t) - y(t)`` against the exact reference on the fine grid.

Because both pipelines call the same objects in the same order, the ROS
loop reproduces these numbers (``test_closed_loop.py``).
"""

from dataclasses import dataclass, field
import math

import numpy as np

from . import metrics
from .control import Controller, ControllerDesign, design
from .feedforward import (DEFAULT_ORDERS, FeedforwardStream, check_orders,
                          physical_theta)
from .plant import ModalModel, PlantOptions, joint_plants
from .trajectory import plan_joints

__all__ = ['LoopResult', 'Setup', 'paper_setup', 'reference_samples',
           'run', 'run_method']

TS = 5e-3
SUBSTEPS = 20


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


# The paper's experiment (section 4): a back-and-forth 4th-order move.
PAPER_MOVE = dict(moves=(0.05, -0.05), v=0.5, a=20.0, j=2000.0, d=4e5,
                  dwell=0.3, delay=0.05, repeat=1, quantize=False)


@dataclass
class Setup:
    """
    A complete experiment: reference, plant, controller and timing.

    Every field maps one to one onto a node parameter (see
    ``ff_snap_ros.bringup``), so the offline loop and the ROS loop are
    configured from the same object.

    Attributes
    ----------
    joints : tuple of str
        Joint names.
    move : dict
        Move list and bounds (keys of :data:`PAPER_MOVE`).
    scale, start : tuple of float
        Per-joint factor on the distances and start position (empty: 1, 0).
    plant : ModalModel
        True plant (before the per-joint scales).
    mass_scale, frequency_scale : tuple of float
        Per-joint mismatch of the true plant (empty: 1).
    nominal : ModalModel
        The model K and physical theta come from (default: ``plant``).
    controller : ControllerDesign
    options : PlantOptions
    ts : float
        Control period [s].
    substeps : int
    samples : int
        Run length K (0: ``ceil(duration / ts)`` samples of the reference).

    """

    joints: tuple = ('joint1',)
    move: dict = field(default_factory=lambda: dict(PAPER_MOVE))
    scale: tuple = ()
    start: tuple = ()
    plant: ModalModel = field(default_factory=ModalModel)
    mass_scale: tuple = ()
    frequency_scale: tuple = ()
    nominal: ModalModel = None
    controller: ControllerDesign = None
    options: PlantOptions = field(default_factory=PlantOptions)
    ts: float = TS
    substeps: int = SUBSTEPS
    samples: int = 0

    def __post_init__(self):
        """Fill the defaults that depend on other fields; plan."""
        self.joints = tuple(self.joints)
        self.move = dict(PAPER_MOVE, **self.move)
        if self.nominal is None:
            self.nominal = self.plant
        if self.controller is None:
            self.controller = ControllerDesign(mass=self.nominal.m)
        mv = self.move
        self.reference = plan_joints(
            len(self.joints), mv['moves'], mv['v'], mv['a'], mv['j'],
            mv['d'], scale=list(self.scale), start=list(self.start),
            dwell=mv['dwell'], delay=mv['delay'], repeat=mv['repeat'],
            ts=self.ts, quantize=mv['quantize'])
        self.rest_reference = plan_joints(
            len(self.joints), [0.0], mv['v'], mv['a'], mv['j'], mv['d'],
            start=list(self.start))
        if not self.samples:
            self.samples = int(math.ceil(self.reference.duration / self.ts))
        self.true_plants = [s.model for s in self.make_plants().sims]

    @property
    def joints_n(self):
        """Return the number of joints J."""
        return len(self.joints)

    def theta(self, orders=DEFAULT_ORDERS):
        """Physical theta of the nominal model for every joint, (J, B)."""
        return np.tile(physical_theta(self.nominal, orders),
                       (self.joints_n, 1))

    def make_plants(self):
        """Fresh simulators of the true plants, at rest (seed + j)."""
        return joint_plants(self.plant, self.joints_n, self.ts,
                            self.substeps, self.options, self.mass_scale,
                            self.frequency_scale, self.start)

    def make_controller(self):
        """Return a fresh streaming K for all joints."""
        b, a = design(self.controller, self.ts)
        return Controller(b, a, self.joints_n)


def paper_setup(joints=1, **kwargs):
    """
    Return the paper's setup: two-inertia stage, 5 ms, 250 us grid.

    Parameters
    ----------
    joints : int
        Number of joints (named joint1 ... jointJ).
    **kwargs
        Any other :class:`Setup` field.

    """
    names = tuple('joint%d' % (i + 1) for i in range(joints))
    return Setup(joints=names, **kwargs)


def reference_samples(reference, ts, samples, shift=0.0):
    """Evaluate the reference at ``k Ts + shift``: shape (J, samples, 5)."""
    return reference.evaluate(np.arange(samples) * ts + shift)


def run(setup, feedforward=None, ff_shift=0.0, plants=None,
        injection=False):
    """
    Run the closed loop once.

    Parameters
    ----------
    setup : Setup
        The experiment.
    feedforward : FeedforwardStream or None
        None: feedback only.
    ff_shift : float
        Time shift of the reference the feedforward sees [s] (``Ts/2`` for
        the half-sample baseline).
    plants : JointPlants, optional
        Simulators to use (default: fresh ones from the setup).
    injection : bool
        The feedforward still sees the setup's reference, but the feedback
        (and e(t)) sees a reference held at the start positions: the trial
        that measures the loop's response to the injected feedforward
        alone (data-driven ILC).

    Returns
    -------
    LoopResult

    """
    ts, n, kk = setup.ts, setup.substeps, setup.samples
    jj = setup.joints_n
    plants = plants or setup.make_plants()
    ctrl = setup.make_controller()
    preview = feedforward.preview if feedforward is not None else 0
    ref = setup.rest_reference if injection else setup.reference
    x_ref = reference_samples(ref, ts, kk)
    x_ff = (reference_samples(setup.reference, ts, kk + preview, ff_shift)
            if feedforward is not None else None)
    t_fine = (np.arange(kk)[:, None] * ts
              + np.arange(n)[None, :] * (ts / n)).reshape(-1)
    x_fine = ref.evaluate(t_fine)
    r_fine = x_fine[..., 0]
    y = np.zeros((jj, kk))
    u = np.zeros((jj, kk))
    u_ff = np.zeros((jj, kk))
    y_fine = np.zeros((jj, kk * n))
    pushed = 0
    pending = []
    for k in range(kk):
        y[:, k] = plants.measure()
        if feedforward is not None:
            while pushed <= k + preview:
                first, vals = feedforward.push(x_ff[:, pushed])
                pushed += 1
                if vals.shape[1]:
                    pending.append((first, vals.copy()))
            while pending and pending[0][0] + pending[0][1].shape[1] <= k:
                pending.pop(0)
            first, vals = pending[0]
            u_ff[:, k] = vals[:, k - first]
        u[:, k] = ctrl.step(x_ref[:, k, 0] - y[:, k]) + u_ff[:, k]
        y_fine[:, k * n:(k + 1) * n] = plants.step(u[:, k])
    return LoopResult(ts=ts, substeps=n, t=np.arange(kk) * ts,
                      t_fine=t_fine, r=x_ref[..., 0], y=y, u=u, u_ff=u_ff,
                      r_fine=r_fine, y_fine=y_fine, e_fine=r_fine - y_fine,
                      v_fine=x_fine[..., 1], a_fine=x_fine[..., 2])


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


METHODS = ('feedback', 'sampled', 'sampled_half', 'bd', 'mr')


def run_method(setup, method, theta=None, orders=DEFAULT_ORDERS,
               injection=False):
    """
    Run one of the comparison's methods.

    Parameters
    ----------
    setup : Setup
        The experiment.
    method : {'feedback', 'sampled', 'sampled_half', 'bd', 'mr'}
        Feedback only; analytic derivatives sampled at k Ts; the same half
        a sample later; backward differentiator; multirate ZOH.
    theta : array_like, shape (J, B), optional
        Default: physical theta of the nominal models.
    orders : sequence of int
        Basis derivative orders.
    injection : bool
        Feedback sees the reference at rest (see :func:`run`).

    Returns
    -------
    LoopResult

    """
    if method not in METHODS:
        raise ValueError('method must be one of %s, got %r'
                         % (METHODS, method))
    orders = check_orders(orders)
    if method == 'feedback':
        return run(setup, None, injection=injection)
    theta = setup.theta(orders) if theta is None else theta
    diff = 'sampled' if method.startswith('sampled') else method
    ff = FeedforwardStream(setup.joints_n, setup.ts, theta, orders, diff)
    shift = setup.ts / 2 if method == 'sampled_half' else 0.0
    return run(setup, ff, ff_shift=shift, injection=injection)
