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
Task flexibility, offline: a theta learned on one move, applied to others.

The offline half of ``make flex`` (whose ROS version runs the same
numbers through the nodes): :func:`move_family` is a family of unseen moves that
vary distance (down to a tiny move that reaches only the snap bound),
direction, bounds and dwell, with a two-joint member; :func:`transfer`
learns theta on the training setup (converged norm-optimal ILC,
:func:`.ilc.converged`) and runs it unchanged on each member, beside that
member's own optimum (ILC converged on it) and its free-u_ff lower bound.

A move lasting a few samples leaves few frames of the mr differentiator
(4 samples for snap), and the reference's energy sits at frequencies where
the low-order model ``m s^2 + D s^4`` is no longer the plant's inverse:
there the transferred theta and the own optimum differ most.
"""

import dataclasses

import numpy as np

from . import ilc
from . import loop
from .errors import ConfigurationError
from .feedforward import DEFAULT_ORDERS

__all__ = ['move_family', 'transfer']


def move_family(setup):
    """
    Return the unseen moves, ``[(name, Setup)]``, from a training setup.

    Nine members; the paper's bounds unless said.  ``tiny`` is 50 urad:
    it reaches only the snap bound and lasts a few samples.
    """
    def var(joints=1, **move):
        names = tuple('joint%d' % (i + 1) for i in range(joints))
        scale = (1.0, -0.6) if joints == 2 else ()
        return dataclasses.replace(
            setup, joints=names, scale=scale, move=dict(setup.move, **move),
            mass_scale=setup.mass_scale * joints if setup.mass_scale else (),
            frequency_scale=(setup.frequency_scale * joints
                             if setup.frequency_scale else ()),
            start=(), samples=0)
    return [
        ('0.02 rad', var(moves=(0.02,))),
        ('0.2 rad', var(moves=(0.2,))),
        ('-0.1 rad', var(moves=(-0.1,))),
        ('tiny 5e-5 rad', var(moves=(5e-5,))),
        ('a, j halved', var(moves=(0.05, -0.05), a=10.0, j=1000.0)),
        ('snap bound x4', var(moves=(0.05,), d=1.6e6)),
        ('dwell 0.05 s, 3 moves', var(moves=(0.03, 0.03, -0.06),
                                      dwell=0.05)),
        ('v bound 0.2', var(moves=(0.1,), v=0.2)),
        ('two joints (1, -0.6)', var(joints=2, moves=(0.08,))),
    ]


def _rms(result):
    return float(result.summary()['all']['rms'])


def transfer(setup, family, method, orders=DEFAULT_ORDERS):
    """
    Learn theta on ``setup``, run it on every member of ``family``.

    Returns
    -------
    theta : ndarray, shape (B,)
        Learned on the training setup (its first joint).
    rows : list of dict
        Per member: ``name``, ``samples``, ``transferred`` (RMS e(t) with
        the learned theta), ``own`` (with the member's own converged
        theta; nan, with the reason in ``note``, when that theta is not
        defined), ``lower_bound`` and ``physical`` (nominal physical
        theta).

    """
    theta, _ = ilc.converged(setup, orders, method)
    rows = []
    for name, member in family:
        th = np.tile(theta[0], (member.n_joints, 1))
        note = ''
        try:
            own, _ = ilc.converged(member, orders, method)
            own_rms = _rms(loop.run_method(member, method, theta=own,
                                           orders=orders))
        except ConfigurationError as exc:
            # E.g. a sampled snap that is zero at every sample: snap
            # pulses shorter than Ts fall between the sampling instants.
            own_rms, note = float('nan'), str(exc)
        _, e = ilc.lower_bound(member, plant='true')
        rows.append(dict(
            name=name, samples=member.samples, note=note,
            transferred=_rms(loop.run_method(member, method, theta=th,
                                             orders=orders)),
            own=own_rms,
            physical=_rms(loop.run_method(member, method, orders=orders)),
            lower_bound=float(np.sqrt(np.mean(e ** 2)))))
    return theta[0], rows
