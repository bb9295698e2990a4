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
An experiment as plain data: reference, plant, controller and timing.

:class:`Setup` holds what the offline loop (:mod:`.loop`) and the ROS
bringup (``ff_snap_ros.bringup.node_configs``) are configured from, so the
two pipelines run the same experiment.  It builds its reference, plants
and controller only when asked; a variant is ``dataclasses.replace(setup,
field=value)``, which keeps every other field.
"""

from dataclasses import dataclass, field
import functools
import math

import numpy as np

from . import paper
from .control import Controller, ControllerDesign, design
from .feedforward import DEFAULT_ORDERS, physical_theta
from .plant import Actuation, ModalModel, PlantOptions, joint_plants
from .trajectory import plan_joints

__all__ = ['Setup', 'paper_setup', 'realtime_delay']


@dataclass(frozen=True)
class Setup:
    """
    A complete experiment: reference, plant, controller and timing.

    Every field maps one to one onto a node parameter (see
    ``ff_snap_ros.bringup.node_configs``, tested field by field).

    Attributes
    ----------
    joints : tuple of str
        Joint names, in order.
    move : dict
        Move list and bounds (keys of :data:`.paper.MOVE`; missing keys
        take the paper's values).
    scale, start : tuple of float
        Per-joint factor on the distances and start position (empty: 1, 0).
    plant : PlantModel
        True plant (before the per-joint scales).
    mass_scale, frequency_scale : tuple of float
        Per-joint mismatch of the true plant (empty: 1).
    nominal : PlantModel
        The model K and physical theta come from (default: ``plant``).
    controller : ControllerDesign
        Default: the paper's K for the nominal mass.
    options : PlantOptions
    ts : float
        Control period [s].
    substeps : int
        Fine-grid points per period.
    samples : int
        Run length K (0: ``ceil(duration / ts)`` samples of the reference).
    actuation_delay : float
        D [s]: the true plant applies u[k] on ``[k Ts + D, (k+1) Ts + D)``
        (:class:`~.plant.Actuation`), as a drive with synchronous outputs.
    compensated_delay : float or None
        The D the reference timing and the feedforward are designed for
        (None: ``actuation_delay``, i.e. compensated exactly).  The
        feedforward sees ``r(k Ts + D)`` and every move starts ``D`` after
        its sample, so that on the grid where the input acts the
        experiment is the one of ``D = 0``; feedback still compares
        ``y[k]`` with ``r(k Ts)``.

    """

    joints: tuple = ('joint1',)
    move: dict = field(default_factory=lambda: dict(paper.MOVE))
    scale: tuple = ()
    start: tuple = ()
    plant: ModalModel = field(default_factory=ModalModel)
    mass_scale: tuple = ()
    frequency_scale: tuple = ()
    nominal: ModalModel = None
    controller: ControllerDesign = None
    options: PlantOptions = field(default_factory=PlantOptions)
    ts: float = paper.TS
    substeps: int = paper.SUBSTEPS
    samples: int = 0
    actuation_delay: float = 0.0
    compensated_delay: float = None

    def __post_init__(self):
        """Normalise the fields and fill the defaults that depend on others."""
        def put(name, value):
            object.__setattr__(self, name, value)
        put('joints', tuple(self.joints))
        for name in ('scale', 'start', 'mass_scale', 'frequency_scale'):
            put(name, tuple(float(v) for v in getattr(self, name)))
        put('move', dict(paper.MOVE, **self.move))
        if self.nominal is None:
            put('nominal', self.plant)
        if self.controller is None:
            put('controller', ControllerDesign(mass=self.nominal.mass))
        put('actuation_delay', Actuation(self.ts,
                                         self.actuation_delay).total)
        if self.compensated_delay is not None:
            put('compensated_delay',
                Actuation(self.ts, self.compensated_delay).total)
        if not self.samples:
            put('samples', int(math.ceil(self.reference.duration / self.ts)))

    @property
    def compensation(self):
        """Return the D the reference and feedforward are designed for [s]."""
        if self.compensated_delay is None:
            return self.actuation_delay
        return self.compensated_delay

    @property
    def n_joints(self):
        """Return the number of joints J."""
        return len(self.joints)

    def _plan(self, moves, start):
        mv = self.move
        return plan_joints(
            self.n_joints, moves, mv['v'], mv['a'], mv['j'], mv['d'],
            scale=list(self.scale), start=list(start), dwell=mv['dwell'],
            delay=mv['start_delay'] + self.compensation,
            repeat=mv['repeat'], ts=self.ts,
            quantize=mv['quantize'])

    @functools.cached_property
    def reference(self):
        """Return the reference of every joint (planned once, on demand)."""
        return self._plan(self.move['moves'], self.start)

    @functools.cached_property
    def rest_reference(self):
        """Return a reference that holds every joint at its start."""
        mv = self.move
        return plan_joints(self.n_joints, [0.0], mv['v'], mv['a'], mv['j'],
                           mv['d'], start=list(self.start))

    def theta(self, orders=DEFAULT_ORDERS):
        """Physical theta of the nominal model for every joint, (J, B)."""
        return np.tile(physical_theta(self.nominal, orders),
                       (self.n_joints, 1))

    def make_plants(self):
        """Fresh simulators of the true plants, at rest (seed + j)."""
        return joint_plants(self.plant, self.n_joints, self.ts,
                            self.substeps, self.options, self.mass_scale,
                            self.frequency_scale, self.start,
                            self.actuation_delay)

    def make_controller(self):
        """Return a fresh streaming K for all joints."""
        b, a = design(self.controller, self.ts)
        return Controller(b, a, self.n_joints)


def realtime_delay(ts=paper.TS):
    """Return the real-time loop's default actuation delay D at ``ts`` [s]."""
    return ts * paper.ACTUATION_DELAY_PERIODS


def paper_setup(n_joints=1, **kwargs):
    """
    Return the paper's setup: two-inertia stage, 5 ms, 250 us grid.

    Parameters
    ----------
    n_joints : int
        Number of joints, named joint1 ... jointJ.
    **kwargs
        Any other :class:`Setup` field.

    """
    names = tuple('joint%d' % (i + 1) for i in range(n_joints))
    return Setup(joints=names, **kwargs)
