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

import math

import numpy as np

from .differentiators import BdStream, MrStream, xi_bd, xi_mr

__all__ = [
    'DEFAULT_ORDERS', 'DIFFERENTIATORS', 'FeedforwardStream', 'basis',
    'check_orders', 'check_theta', 'feedforward', 'physical_theta',
    'preview_samples', 'snap_coefficient',
]

DEFAULT_ORDERS = (1, 2, 4)
DIFFERENTIATORS = ('mr', 'bd', 'sampled')


def check_orders(orders):
    """Validate a basis: a non-empty, strictly increasing tuple of ints >= 1."""
    try:
        orders = tuple(int(o) for o in orders)
    except (TypeError, ValueError):
        raise ValueError('orders must be a sequence of integers, got %r'
                         % (orders,)) from None
    if not orders or any(o < 1 for o in orders) or any(
            b <= a for a, b in zip(orders, orders[1:])):
        raise ValueError('orders must be strictly increasing integers >= 1, '
                         'got %r' % (orders,))
    return orders


def _check_differentiator(differentiator):
    if differentiator not in DIFFERENTIATORS:
        raise ValueError('differentiator must be one of %s, got %r'
                         % (DIFFERENTIATORS, differentiator))
    return differentiator


def check_theta(theta, joints, n_basis):
    """
    Return theta as a finite float array of shape (J, B), or raise.

    A 1-D theta of length B is accepted for one joint, and a flat sequence
    of length J*B (joint-major) for J joints.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.ndim <= 1 and theta.size == joints * n_basis:
        theta = theta.reshape(joints, n_basis)
    if theta.shape != (joints, n_basis):
        raise ValueError('theta must have %d x %d = %d entries (joints x '
                         'basis orders), got shape %s'
                         % (joints, n_basis, joints * n_basis, theta.shape))
    if not np.all(np.isfinite(theta)):
        raise ValueError('theta contains non-finite values')
    return theta.copy()


def snap_coefficient(m, k, omega):
    """
    Low-frequency snap coefficient ``D`` of eq. (8) [kg s^2].

    ``D = -m sum_i k_i prod_{j != i} w_j^2 / prod_i w_i^2 = -m sum_i k_i/w_i^2``.

    Parameters
    ----------
    m : float
        Total mass [kg], > 0.
    k : array_like, shape (n_fl,)
        Mode gains (normally +-1).
    omega : array_like, shape (n_fl,)
        Resonance frequencies [rad/s], > 0.

    """
    k = np.atleast_1d(np.asarray(k, dtype=float))
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    if not (math.isfinite(m) and m > 0):
        raise ValueError('m must be finite and > 0, got %r' % (m,))
    if k.shape != omega.shape:
        raise ValueError('k and omega must have the same length')
    if not (np.all(np.isfinite(omega)) and np.all(omega > 0)):
        raise ValueError('omega must be finite and > 0')
    if not np.all(np.isfinite(k)):
        raise ValueError('k must be finite')
    # The product form of eq. (8), evaluated as written.
    num = sum(k[i] * np.prod(np.delete(omega, i) ** 2) for i in range(k.size))
    return float(-m * num / np.prod(omega ** 2))


def physical_theta(model, orders=DEFAULT_ORDERS):
    """
    Physical theta for a modal model, one value per basis order.

    Order 1 gets the viscous friction ``c``, order 2 the mass ``m``, order 4
    the snap coefficient ``D`` (eq. 8); any other order gets 0.

    Parameters
    ----------
    model : object
        With attributes ``m``, ``k``, ``omega`` and optionally ``viscous``
        (e.g. :class:`ff_snap_ros.core.plant.ModalModel`).
    orders : sequence of int
        Basis derivative orders.

    Returns
    -------
    theta : ndarray, shape (B,)

    """
    orders = check_orders(orders)
    values = {1: float(getattr(model, 'viscous', 0.0)),
              2: float(model.m),
              4: snap_coefficient(model.m, model.k, model.omega)}
    return np.array([values.get(o, 0.0) for o in orders])


def preview_samples(orders, differentiator):
    """
    Return the reference preview [samples] the streaming form needs.

    ``max(n)`` for mr (one frame of the highest order), ``max(ceil(n/2))``
    for bd; 0 for a sampled velocity alone.
    """
    orders = check_orders(orders)
    _check_differentiator(differentiator)
    if differentiator == 'mr':
        return max(orders)
    if differentiator == 'sampled':
        return 0
    return max((o + 1) // 2 for o in orders)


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
    differentiator : {'mr', 'bd', 'sampled'}
        Which sampled-data differentiator realises ``xi^n``.
    sampled_velocity : bool
        Order 1 is the sampled ``r'(k Ts)`` (the paper's choice).

    Returns
    -------
    psi : ndarray, shape (..., K, B)

    """
    orders = check_orders(orders)
    _check_differentiator(differentiator)
    x = np.asarray(x, dtype=float)
    cols = []
    for o in orders:
        if (o == 1 and sampled_velocity) or differentiator == 'sampled':
            if x.shape[-1] <= o or not np.all(np.isfinite(x[..., o])):
                raise ValueError('x must carry a finite column for '
                                 'derivative order %d' % o)
            cols.append(x[..., o])
        elif differentiator == 'mr':
            cols.append(xi_mr(x, o, ts))
        else:
            cols.append(xi_bd(x[..., 0], o, ts))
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
    joints : int
    ts : float
        Sampling time [s].
    theta : array_like, shape (J, B)
    orders : sequence of int
    differentiator : {'mr', 'bd'}
    sampled_velocity : bool

    """

    def __init__(self, joints, ts, theta, orders=DEFAULT_ORDERS,
                 differentiator='mr', sampled_velocity=True):
        self.orders = check_orders(orders)
        self.differentiator = _check_differentiator(differentiator)
        self.joints = int(joints)
        self.ts = float(ts)
        self.theta = check_theta(theta, self.joints, len(self.orders))
        self._theta_t = self.theta.T.copy()      # (B, J), for the products
        self._pending = None
        self.sampled_velocity = bool(sampled_velocity)
        self.preview = preview_samples(self.orders, differentiator)
        self.width = max(max(self.orders), 2)
        if differentiator == 'sampled':
            self.width = max(self.orders) + 1
        streams = []
        for o in self.orders:
            if (o == 1 and sampled_velocity) or differentiator == 'sampled':
                streams.append(o)
            elif differentiator == 'mr':
                streams.append(MrStream(o, ts, self.joints))
            else:
                streams.append(BdStream(o, ts, self.joints))
        self._streams = streams
        frames = [s.n for s in streams
                  if isinstance(s, MrStream)] or [1]
        self.superframe = math.lcm(*frames)
        # Ring of basis values: ring[b, j, k % size].
        self._size = 2 * (self.preview + self.superframe) + 2
        self._ring = np.zeros((len(self.orders), self.joints, self._size))
        self._defined = np.zeros(len(self.orders), dtype=np.int64)
        self.received = 0
        self.emitted = 0
        self._out = np.zeros((self.joints, self._size))

    def set_theta(self, theta):
        """
        Schedule a new theta for the next super-frame boundary.

        Raises ``ValueError`` (and changes nothing) on a wrong shape or a
        non-finite value.
        """
        self._pending = check_theta(theta, self.joints, len(self.orders))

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
        if x.ndim == 1 and self.joints == 1:
            x = x[None]
        if x.shape[0] != self.joints or x.ndim != 2 \
                or x.shape[1] < self.width:
            raise ValueError('reference sample must have shape (%d, >=%d), '
                             'got %s' % (self.joints, self.width, x.shape))
        if not np.all(np.isfinite(x[:, :self.width])):
            raise ValueError('reference sample %d contains non-finite values'
                             % self.received)
        k = self.received
        size = self._size
        for b, stream in enumerate(self._streams):
            if isinstance(stream, int):       # a sampled derivative
                self._ring[b, :, k % size] = x[:, stream]
                self._defined[b] = k + 1
                continue
            out = stream._consume(x)          # x is validated above
            for c in range(out.shape[1]):
                self._ring[b, :, (stream.emitted - out.shape[1] + c) % size] \
                    = out[:, c]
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
