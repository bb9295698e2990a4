"""The offline sampled-data closed loop of Fig. 1, with no ROS.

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

from dataclasses import dataclass
import math

import numpy as np

from . import metrics
from .control import Controller, ControllerDesign, design
from .feedforward import (DEFAULT_ORDERS, FeedforwardStream, check_orders,
                          physical_theta)
from .plant import JointPlants, ModalModel, PlantOptions, PlantSimulator
from .trajectory import MultiJointReference, plan_sequence

__all__ = ['LoopResult', 'Setup', 'paper_setup', 'reference_samples',
           'run', 'run_method']

TS = 5e-3
SUBSTEPS = 20


@dataclass
class LoopResult:
    """Everything one closed-loop run records.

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

    def summary(self, phases=None):
        """Metrics of e(t) (see :func:`.metrics.summarize`)."""
        return metrics.summarize(self.t_fine, self.e_fine, self.substeps,
                                 phases)


@dataclass
class Setup:
    """A complete experiment: reference, plant, controller and timing.

    Attributes
    ----------
    reference : MultiJointReference
    plants : list of ModalModel
        True plant of each joint.
    nominal : list of ModalModel
        Model each joint's controller and physical theta come from.
    controller : ControllerDesign
    ts : float
    substeps : int
    samples : int
        Number of control samples K.
    options : PlantOptions

    """

    reference: MultiJointReference
    plants: list
    nominal: list
    controller: ControllerDesign
    ts: float = TS
    substeps: int = SUBSTEPS
    samples: int = 0
    options: PlantOptions = None

    @property
    def joints(self):
        """Number of joints J."""
        return self.reference.joints

    def theta(self, orders=DEFAULT_ORDERS):
        """Physical theta of every joint's nominal model, shape (J, B)."""
        return np.stack([physical_theta(m, orders) for m in self.nominal])

    def make_plants(self):
        """Fresh simulators of the true plants, at rest."""
        return JointPlants([PlantSimulator(m, self.ts, self.substeps,
                                           self.options)
                            for m in self.plants])

    def make_controller(self):
        """A fresh streaming K for all joints."""
        b, a = design(self.controller, self.ts)
        return Controller(b, a, self.joints)


# The paper's experiment (section 4): a back-and-forth 4th-order move.
PAPER_MOVE = dict(moves=(0.05, -0.05), v=0.5, a=20.0, j=2000.0, d=4e5,
                  dwell=0.3, delay=0.05)


def paper_setup(joints=1, samples=None, move=None, plant=None, nominal=None,
                controller=None, options=None, ts=TS, substeps=SUBSTEPS):
    """The paper's setup: two-inertia stage, 5 ms, 250 us evaluation grid.

    Parameters
    ----------
    joints : int
        Identical joints to run side by side.
    samples : int, optional
        Run length; default: the reference plus 0.3 s of settling.
    move : dict, optional
        Overrides of :data:`PAPER_MOVE`.
    plant, nominal : ModalModel, optional
        True and nominal model (default: the paper's, no mismatch).
    controller : ControllerDesign, optional
    options : PlantOptions, optional

    Returns
    -------
    Setup

    """
    mv = dict(PAPER_MOVE, **(move or {}))
    seq = plan_sequence(mv['moves'], mv['v'], mv['a'], mv['j'], mv['d'],
                        dwell=mv['dwell'], delay=mv['delay'])
    ref = MultiJointReference([seq] * joints)
    plant = plant or ModalModel()
    nominal = nominal or plant
    if samples is None:
        samples = int(math.ceil(ref.duration / ts))
    return Setup(reference=ref, plants=[plant] * joints,
                 nominal=[nominal] * joints,
                 controller=controller or ControllerDesign(mass=nominal.m),
                 ts=ts, substeps=substeps, samples=samples, options=options)


def reference_samples(reference, ts, samples, shift=0.0):
    """Reference states at ``k Ts + shift``, shape (J, samples, 5)."""
    return reference.evaluate(np.arange(samples) * ts + shift)


def run(setup, feedforward=None, ff_shift=0.0, plants=None):
    """Run the closed loop once.

    Parameters
    ----------
    setup : Setup
    feedforward : FeedforwardStream or None
        None: feedback only.
    ff_shift : float
        Time shift of the reference the feedforward sees [s] (``Ts/2`` for
        the half-sample baseline).
    plants : JointPlants, optional
        Simulators to use (default: fresh ones from the setup).

    Returns
    -------
    LoopResult

    """
    ts, n, kk = setup.ts, setup.substeps, setup.samples
    jj = setup.joints
    plants = plants or setup.make_plants()
    ctrl = setup.make_controller()
    preview = feedforward.preview if feedforward is not None else 0
    x_ref = reference_samples(setup.reference, ts, kk)
    x_ff = (reference_samples(setup.reference, ts, kk + preview, ff_shift)
            if feedforward is not None else None)
    t_fine = (np.arange(kk)[:, None] * ts
              + np.arange(n)[None, :] * (ts / n)).reshape(-1)
    r_fine = setup.reference.evaluate(t_fine)[..., 0]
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
                      r_fine=r_fine, y_fine=y_fine, e_fine=r_fine - y_fine)


METHODS = ('feedback', 'sampled', 'sampled_half', 'bd', 'mr')


def run_method(setup, method, theta=None, orders=DEFAULT_ORDERS):
    """Run one of the comparison's methods.

    Parameters
    ----------
    setup : Setup
    method : {'feedback', 'sampled', 'sampled_half', 'bd', 'mr'}
        Feedback only; analytic derivatives sampled at k Ts; the same half
        a sample later; backward differentiator; multirate ZOH.
    theta : array_like, shape (J, B), optional
        Default: physical theta of the nominal models.
    orders : sequence of int

    Returns
    -------
    LoopResult

    """
    if method not in METHODS:
        raise ValueError('method must be one of %s, got %r'
                         % (METHODS, method))
    orders = check_orders(orders)
    if method == 'feedback':
        return run(setup, None)
    theta = setup.theta(orders) if theta is None else theta
    diff = 'sampled' if method.startswith('sampled') else method
    ff = FeedforwardStream(setup.joints, setup.ts, theta, orders, diff)
    shift = setup.ts / 2 if method == 'sampled_half' else 0.0
    return run(setup, ff, ff_shift=shift)
