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
Linearly parameterised feedforward ``u_ff[k] = Psi[k] theta`` (eqs. 10-14, 35).

A basis is an ordered tuple of derivative orders, default ``(1, 2, 4)``:
velocity (viscous friction), acceleration ``xi^2 r`` and snap ``xi^4 r``;
jerk ``xi^3 r`` may be added.  As in the paper (section 4.2) the velocity
basis is the sampled derivative ``r'(k Ts)`` for both differentiators,
unless ``sampled_velocity=False``, in which case order 1 goes through the
chosen differentiator like every other order.

Besides the paper's two differentiators, ``'sampled'`` takes the analytic
derivatives of the reference sampled at ``k Ts`` (``x[..., o]``): the naive
baseline.  Fed with a reference shifted by half a sample it becomes the
ZOH-aware half-sample baseline.

theta has one entry per basis order and joint: shape (J, B).  Its physical
values are ``theta_v = c`` (viscous friction [N s/m]), ``theta_a = m``
(mass [kg]) and ``theta_s = D`` (eq. 8, [kg s^2]); see
:func:`physical_theta`.
"""

import functools
import math

import numpy as np

from .differentiators import differentiator as _lookup, DIFFERENTIATORS
from .errors import ConfigurationError
from .plant import snap_coefficient
from .ptc import INVERSIONS

__all__ = [
    'DEFAULT_ORDERS', 'DIFFERENTIATORS', 'FeedforwardStream',
    'IndexedFeedforward', 'basis',
    'check_orders', 'check_theta', 'feedforward', 'physical_theta',
    'preview_samples', 'snap_coefficient',
]

DEFAULT_ORDERS = (1, 2, 4)


def check_orders(orders):
    """Validate a basis: a non-empty, strictly increasing tuple of ints >= 1."""
    try:
        orders = tuple(int(o) for o in orders)
    except (TypeError, ValueError):
        raise ConfigurationError(
            'orders must be a sequence of integers, got %r' %
            (orders,)) from None
    if not orders or any(o < 1 for o in orders) or any(
            b <= a for a, b in zip(orders, orders[1:])):
        raise ConfigurationError(
            'orders must be strictly increasing integers >= 1, '
            'got %r' %
            (orders,))
    return orders


def per_order(orders, differentiator, sampled_velocity=True):
    """
    Return the differentiator that realises each basis order.

    Order 1 is the sampled ``r'(k Ts)`` when ``sampled_velocity`` (the
    paper's choice); every other order uses ``differentiator`` (a
    registered name, see :data:`.differentiators.DIFFERENTIATORS`).

    Returns
    -------
    list of Differentiator, one per order

    """
    orders = check_orders(orders)
    diff = _lookup(differentiator)
    sampled = DIFFERENTIATORS['sampled']
    return [sampled if (o == 1 and sampled_velocity) else diff
            for o in orders]


def check_theta(theta, n_joints, n_basis):
    """
    Return theta as a finite float array of shape (J, B), or raise.

    A 1-D theta of length B is accepted for one joint, and a flat sequence
    of length J*B (joint-major) for J joints.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.ndim <= 1 and theta.size == n_joints * n_basis:
        theta = theta.reshape(n_joints, n_basis)
    if theta.shape != (n_joints, n_basis):
        raise ConfigurationError(
            'theta must have %d x %d = %d entries (joints x '
            'basis orders), got shape %s' %
            (n_joints, n_basis, n_joints * n_basis, theta.shape))
    if not np.all(np.isfinite(theta)):
        raise ConfigurationError('theta contains non-finite values')
    return theta.copy()


def physical_theta(model, orders=DEFAULT_ORDERS):
    """
    Physical theta of a plant model, one value per basis order.

    Parameters
    ----------
    model : ff_snap_ros.core.plant.PlantModel
        For the modal model: viscous friction ``c`` (order 1), mass ``m``
        (order 2) and the snap coefficient ``D`` of eq. (8) (order 4); for
        any model, see ``PlantModel.physical_theta``.
    orders : sequence of int
        Basis derivative orders.

    Returns
    -------
    theta : ndarray, shape (B,)

    """
    return np.asarray(model.physical_theta(check_orders(orders)), dtype=float)


def preview_samples(orders, differentiator, sampled_velocity=True):
    """
    Return the reference preview [samples] the streaming form needs.

    The largest preview of any order's differentiator: ``max(n)`` for mr
    (one frame of the highest order), ``max(ceil(n/2))`` for bd, 0 for
    sampled derivatives.
    """
    orders = check_orders(orders)
    return max(d.preview(o) for o, d in zip(
        orders, per_order(orders, differentiator, sampled_velocity)))


def basis(x, ts, orders=DEFAULT_ORDERS, differentiator='mr',
          sampled_velocity=True):
    """
    Basis functions ``Psi`` over a whole sampled reference (batch form).

    Parameters
    ----------
    x : array_like, shape (..., K, m)
        Reference states ``[r, r', r'', ...](k Ts)`` with m >= max(orders)
        for mr, m > max(orders) for sampled (m >= 2 suffices for bd).
    ts : float
        Sampling time [s].
    orders : sequence of int
        Basis derivative orders.
    differentiator : str or Differentiator
        Which sampled-data differentiator realises ``xi^n`` (a name in
        :data:`.differentiators.DIFFERENTIATORS`: 'mr', 'bd', 'sampled').
    sampled_velocity : bool
        Order 1 is the sampled ``r'(k Ts)`` (the paper's choice).

    Returns
    -------
    psi : ndarray, shape (..., K, B)

    """
    orders = check_orders(orders)
    x = np.asarray(x, dtype=float)
    cols = [d.batch(x, o, ts) for o, d in zip(
        orders, per_order(orders, differentiator, sampled_velocity))]
    return np.stack(cols, axis=-1)


def feedforward(x, theta, ts, orders=DEFAULT_ORDERS, differentiator='mr',
                sampled_velocity=True):
    """
    Batch feedforward ``u_ff[k] = Psi[k] theta``.

    Parameters
    ----------
    x : array_like, shape (J, K, m) or (K, m)
        Reference states (see :func:`basis`).
    theta : array_like, shape (J, B) or (B,)
        Parameters, one per basis order and joint.
    ts : float
        Sampling time [s].
    orders, differentiator, sampled_velocity
        See :func:`basis`.

    Returns
    -------
    u_ff : ndarray, shape (J, K) or (K,)

    """
    orders = check_orders(orders)
    x = np.asarray(x, dtype=float)
    single = x.ndim == 2
    xj = x[None] if single else x
    th = check_theta(theta, xj.shape[0], len(orders))
    psi = basis(xj, ts, orders, differentiator, sampled_velocity)
    u = np.einsum('jkb,jb->jk', psi, th)
    return u[0] if single else u


class FeedforwardStream:
    """
    Streaming ``u_ff[k] = Psi[k] theta`` for J joints.

    Push one reference state per control sample; ``u_ff[k]`` becomes
    available once every basis function is defined at ``k``, i.e. after
    :func:`preview_samples` further samples.  All coefficients are
    precomputed here; a push does a few small products into preallocated
    buffers.

    theta changes (:meth:`set_theta`) take effect at the next *super-frame*
    boundary: the least common multiple of the mr frame lengths (1 for bd),
    so that no mr frame is ever computed with two thetas.

    Parameters
    ----------
    n_joints : int
    ts : float
        Sampling time [s].
    theta : array_like, shape (J, B)
    orders : sequence of int
    differentiator : str or Differentiator
        A registered name (see :func:`basis`).
    sampled_velocity : bool

    """

    def __init__(self, n_joints, ts, theta, orders=DEFAULT_ORDERS,
                 differentiator='mr', sampled_velocity=True):
        self.orders = check_orders(orders)
        diffs = per_order(self.orders, differentiator, sampled_velocity)
        self.differentiator = _lookup(differentiator).name
        self.n_joints = int(n_joints)
        self.ts = float(ts)
        self.theta = check_theta(theta, self.n_joints, len(self.orders))
        self._theta_t = self.theta.T.copy()      # (B, J), for the products
        self._pending = None
        self.sampled_velocity = bool(sampled_velocity)
        self.preview = max(d.preview(o) for o, d in zip(self.orders, diffs))
        self.width = max(d.width(o) for o, d in zip(self.orders, diffs))
        self._streams = [d.stream(o, ts, self.n_joints)
                         for o, d in zip(self.orders, diffs)]
        self.superframe = math.lcm(*(d.frame(o) for o, d in zip(
            self.orders, diffs)))
        # Ring of basis values: ring[b, j, k % size].
        self._size = 2 * (self.preview + self.superframe) + 2
        self._ring = np.zeros((len(self.orders), self.n_joints, self._size))
        self._defined = np.zeros(len(self.orders), dtype=np.int64)
        self.received = 0
        self.emitted = 0
        self._out = np.zeros((self.n_joints, self._size))

    def set_theta(self, theta):
        """
        Schedule a new theta for the next super-frame boundary.

        Raises ``ValueError`` (and changes nothing) on a wrong shape or a
        non-finite value.
        """
        self._pending = check_theta(theta, self.n_joints, len(self.orders))

    def push(self, x):
        """
        Consume the reference state for sample ``k = received``.

        Parameters
        ----------
        x : array_like, shape (J, m), m >= max(max(orders), 2)
            Reference state ``[r, r', ...]`` of every joint.

        Returns
        -------
        first : int
            Index of the first newly available output.
        u_ff : ndarray, shape (J, c)
            The ``c >= 0`` newly available outputs, ``first ... first+c-1``
            (a view, valid until the next push).

        """
        x = np.asarray(x, dtype=float)
        if x.ndim == 1 and self.n_joints == 1:
            x = x[None]
        if x.shape[0] != self.n_joints or x.ndim != 2 \
                or x.shape[1] < self.width:
            raise ConfigurationError(
                'reference sample must have shape (%d, >=%d), '
                'got %s' %
                (self.n_joints, self.width, x.shape))
        if not np.isfinite(x[:, :self.width]).all():
            raise ConfigurationError(
                'reference sample %d contains non-finite values' %
                self.received)
        size = self._size
        for b, stream in enumerate(self._streams):
            out = stream.consume(x)           # x is validated above
            c = out.shape[1]
            for i in range(c):
                self._ring[b, :, (stream.emitted - c + i) % size] = out[:, i]
            self._defined[b] = stream.emitted
        self.received += 1
        ready = int(self._defined.min())
        first = self.emitted
        count = ready - first
        for i in range(count):
            idx = first + i
            if idx % self.superframe == 0 and self._pending is not None:
                self.theta = self._pending
                self._theta_t = self.theta.T.copy()
                self._pending = None
            slot = idx % size
            # u_ff[j] = sum_b Psi[b, j] theta[j, b]
            np.sum(self._ring[:, :, slot] * self._theta_t, axis=0,
                   out=self._out[:, i])
        self.emitted = ready
        return first, self._out[:, :count]


class IndexedFeedforward:
    """
    Feedforward over reference samples that carry absolute indices.

    What feedforward_node does with its input stream, as a core object:
    reference messages arrive as ``(k0, states)`` batches that may
    overlap the samples already pushed (preview windows), skip ahead, or
    repeat samples with new values.  The policy:

    * samples already pushed with the same values are skipped;
    * a batch that skips samples restarts the stream at its first sample
      (``'gap'``);
    * a batch that repeats a pushed sample with other values is a new
      reference: the stream restarts there (``'changed'``).

    Parameters
    ----------
    n_joints, ts, theta, orders, differentiator, sampled_velocity
        As :class:`FeedforwardStream`.
    history : int
        Recent reference samples kept to detect a changed reference.
    inversion : str, optional
        A model inversion of :data:`.ptc.INVERSIONS` ('ptc') instead of
        the basis: the stream is that inversion of ``model``, and theta,
        orders, differentiator and sampled_velocity are not used.
    model : PlantModel, optional
        The nominal model the inversion inverts (with ``inversion``).

    """

    def __init__(self, n_joints, ts, theta, orders=DEFAULT_ORDERS,
                 differentiator='mr', sampled_velocity=True, history=64,
                 inversion=None, model=None):
        self._args = (int(n_joints), float(ts))
        self._kw = dict(orders=orders, differentiator=differentiator,
                        sampled_velocity=sampled_velocity)
        self.history = int(history)
        self.inversion = inversion or None
        if self.inversion is not None:
            if self.inversion not in INVERSIONS:
                raise ConfigurationError(
                    'inversion must be one of %s, got %r'
                    % (sorted(INVERSIONS), inversion))
            if model is None:
                raise ConfigurationError('an inversion needs a model')
            self._inverse = functools.partial(
                INVERSIONS[self.inversion], model, self._args[1],
                self._args[0])
        self.theta = check_theta(theta, int(n_joints),
                                 len(check_orders(orders)))
        self.restarts = 0
        self.reset()

    def reset(self):
        """Forget the stream; the next batch starts it at its own index."""
        if self.inversion is not None:
            self.stream = self._inverse()
        else:
            self.stream = FeedforwardStream(*self._args, self.theta,
                                            **self._kw)
        self.start = None            # absolute index of stream sample 0
        self._seen = {}              # recent reference states by index

    @property
    def preview(self):
        """Return the preview the stream needs [samples]."""
        return self.stream.preview

    @property
    def width(self):
        """Return the reference derivatives the stream reads."""
        return self.stream.width

    def set_theta(self, theta):
        """Schedule theta for the next super-frame boundary (or raise)."""
        if self.inversion is not None:
            raise ConfigurationError(
                '%s has no theta: it inverts the nominal model'
                % self.inversion)
        theta = check_theta(theta, self._args[0], len(self.stream.orders))
        self.stream.set_theta(theta)
        self.theta = theta

    def push(self, k0, states):
        """
        Consume a batch of reference samples ``k0 .. k0 + P - 1``.

        Parameters
        ----------
        k0 : int
            Absolute index of the first sample.
        states : ndarray, shape (P, J, m)
            Validated reference states.

        Returns
        -------
        emitted : list of (int, ndarray (J,))
            The newly defined ``(k, u_ff[k])``, in order (copies).
        restart : str or None
            Why the stream restarted at ``k0`` ('gap' or 'changed'), if it
            did.

        """
        restart = None
        if self.start is None:
            self.start = k0
        expected = self.start + self.stream.received
        skip = expected - k0
        if skip < 0:
            restart = 'gap'
        elif skip > 0 and any(
                not np.array_equal(self._seen.get(k0 + p), states[p])
                for p in range(min(skip, states.shape[0]))
                if k0 + p in self._seen):
            restart = 'changed'
        if restart is not None:
            self.restarts += 1
            self.reset()
            self.start = k0
            skip = 0
        emitted = []
        for p in range(skip, states.shape[0]):
            first, vals = self.stream.push(states[p])
            self._seen[k0 + p] = states[p]
            for c in range(vals.shape[1]):
                emitted.append((self.start + first + c, vals[:, c].copy()))
        while len(self._seen) > self.history:
            self._seen.pop(min(self._seen))
        return emitted, restart
