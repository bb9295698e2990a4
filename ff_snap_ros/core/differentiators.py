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
Sampled-data differentiators: backward (xi_bd) and multirate ZOH (xi_mr).

Notation follows Mae et al., IFAC-PapersOnLine 55(37), 2022 ("the paper").

* ``xi_bd^n`` (eq. 12) is the phase-compensated backward difference
  ``((1 - z^-1)/Ts)^n z^(n/2)``.  For odd ``n`` the half-sample advance
  ``z^(1/2)`` is realised as ``z (1 + z^-1)/2`` (the average of the current
  and previous value), so ``xi_bd^1`` is the central difference.
* ``xi_mr^n`` (eq. 31) inverts the ZOH-discretised n-th order integrator,
  lifted over ``n`` samples.  Frame ``i`` covers samples ``n*i ... n*i+n-1``
  and its ``n`` outputs are ``B^-1 (x[i+1] - A^n x[i])`` with ``x[i]`` the
  reference state ``[r, r', ..., r^(n-1)]`` at ``t = i*n*Ts`` (eqs. 26-30).
  Fed through a ZOH and the continuous n-th order integrator, these
  samples reproduce the reference state exactly at every frame instant
  (state compatibility, Definition 5).

Conditioning.  In SI units the lifted input matrix ``B`` spans ``Ts^n`` to
``Ts`` and is badly conditioned (about 7e7 for n = 4 at 5 ms).  Here time is
scaled by ``Ts``: with ``x~_j = Ts^j x_j`` and ``u~ = Ts^n u`` every lifted
matrix is a matrix of exact rationals independent of ``Ts``.  They are built
and inverted in exact rational arithmetic (:class:`fractions.Fraction`) and
rounded to float once, so the coefficients are correctly rounded and the
only floating-point work left is one product per frame.

Shapes.  Every function accepts one joint or ``J`` independent joints: the
joint axes lead, time is the last axis of a sample sequence ``r``
(``(..., K)``) and the second-to-last of a state sequence ``x``
(``(..., K, m)`` with column ``j`` the j-th derivative, m >= n).
"""

from dataclasses import dataclass
from fractions import Fraction
import functools
import math

import numpy as np

from .checks import integer, number
from .errors import ConfigurationError

__all__ = [
    'BackwardDifference', 'BdStream', 'DIFFERENTIATORS', 'Differentiator',
    'MrCoefficients', 'MrStream', 'MultirateZOH', 'Sampled', 'SampledStream',
    'bd_taps', 'differentiator', 'lift', 'mr_coefficients', 'xi_bd', 'xi_mr',
    'zoh_integrator',
]


def _check_order(n):
    return integer('n', n)


def _check_ts(ts):
    return number('ts', ts, positive=True)


def _check_finite(name, a):
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ConfigurationError('%s contains non-finite values' % name)
    return a


# ---------------------------------------------------------------------------
# The ZOH-discretised integrator and lifting (eqs. 17, 23, 24).
# ---------------------------------------------------------------------------

def zoh_integrator(n, ts):
    """
    Exact ZOH discretisation of ``1/s^n`` in controllable canonical form.

    The state is ``[y, y', ..., y^(n-1)]`` (eq. 17).  The closed forms are
    ``A_d[i, i+j] = Ts^j / j!`` and ``b_d[i] = Ts^(n-i) / (n-i)!``.

    Parameters
    ----------
    n : int
        Integrator order, >= 1.
    ts : float
        Sampling time [s].

    Returns
    -------
    a_d : ndarray, shape (n, n)
    b_d : ndarray, shape (n,)
    c_d : ndarray, shape (n,)
        Output row ``[1, 0, ..., 0]``.

    """
    n = _check_order(n)
    ts = _check_ts(ts)
    a_d = np.zeros((n, n))
    for i in range(n):
        for j in range(n - i):
            a_d[i, i + j] = ts ** j / math.factorial(j)
    b_d = np.array([ts ** (n - i) / math.factorial(n - i) for i in range(n)])
    c_d = np.zeros(n)
    c_d[0] = 1.0
    return a_d, b_d, c_d


def lift(a, b, c, d, n):
    """
    Lift a discrete-time state-space system over ``n`` samples (eq. 23).

    Parameters
    ----------
    a, b, c, d : array_like
        System matrices, shapes (nx, nx), (nx, nu), (ny, nx), (ny, nu).
    n : int
        Lifting factor.

    Returns
    -------
    al, bl, cl, dl : ndarray
        Shapes (nx, nx), (nx, n*nu), (n*ny, nx), (n*ny, n*nu).

    """
    n = _check_order(n)
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    c = np.asarray(c, dtype=float).reshape(-1, a.shape[0])
    d = np.asarray(d, dtype=float).reshape(c.shape[0], b.shape[1])
    nx, nu = b.shape
    ny = c.shape[0]
    powers = [np.eye(nx)]
    for _ in range(n):
        powers.append(powers[-1] @ a)
    al = powers[n]
    bl = np.hstack([powers[n - 1 - col] @ b for col in range(n)])
    cl = np.vstack([c @ powers[row] for row in range(n)])
    dl = np.zeros((n * ny, n * nu))
    for row in range(n):
        dl[row * ny:(row + 1) * ny, row * nu:(row + 1) * nu] = d
        for col in range(row):
            dl[row * ny:(row + 1) * ny, col * nu:(col + 1) * nu] = (
                c @ powers[row - col - 1] @ b)
    return al, bl, cl, dl


# ---------------------------------------------------------------------------
# Multirate ZOH differentiator coefficients.
# ---------------------------------------------------------------------------

def _fraction_inverse(m):
    """Invert a square matrix of Fractions exactly (Gauss-Jordan)."""
    size = len(m)
    aug = [list(row) + [Fraction(int(i == j)) for j in range(size)]
           for i, row in enumerate(m)]
    for col in range(size):
        pivot = next(r for r in range(col, size) if aug[r][col] != 0)
        aug[col], aug[pivot] = aug[pivot], aug[col]
        piv = aug[col][col]
        aug[col] = [v / piv for v in aug[col]]
        for r in range(size):
            if r != col and aug[r][col] != 0:
                f = aug[r][col]
                aug[r] = [v - f * w for v, w in zip(aug[r], aug[col])]
    return [row[size:] for row in aug]


@functools.lru_cache(maxsize=None)
def _scaled_mr_rationals(n):
    """
    Exact scaled lifted matrices of the n-th integrator (Ts = 1).

    Returns ``(a_n, b, binv)`` as tuples of tuples of Fractions: the lifted
    state matrix ``A~^n``, input matrix ``B~`` and ``B~^-1``.
    """
    # Input held on [c, c+1) (scaled time) moves state x_i at time n by
    # ((n-c)^(n-i) - (n-c-1)^(n-i)) / (n-i)!.
    b = [[Fraction((n - c) ** (n - i) - (n - c - 1) ** (n - i),
                   math.factorial(n - i)) for c in range(n)]
         for i in range(n)]
    # A~^n = exp(n N): entries n^j / j!.
    a_n = [[Fraction(n ** (j - i), math.factorial(j - i)) if j >= i
            else Fraction(0) for j in range(n)] for i in range(n)]
    binv = _fraction_inverse(b)
    return tuple(tuple(tuple(r) for r in m) for m in (a_n, b, binv))


def _to_float(rows):
    return np.array([[float(v) for v in row] for row in rows])


@dataclass(frozen=True)
class MrCoefficients:
    """
    Precomputed coefficients of ``xi_mr^n`` for one (n, Ts).

    A frame is computed as

    ``psi = Ts^-n B~^-1 (S x_next - A~^n S x_prev)``,  ``S = diag(Ts^j)``,

    with ``x`` the SI state ``[r, r', ..., r^(n-1)]``.  The difference is
    formed first, in scaled time: the rounding error it carries is then not
    amplified by ``cond(B~)`` when the frame is integrated back (Definition
    5), which keeps the reproduced states at a few ulps instead of
    ``eps * cond(B~)`` (measured: 1e-15 against 2e-9 for n = 5).

    Attributes
    ----------
    n : int
        Order and frame length [samples].
    ts : float
        Sampling time [s].
    scale : ndarray, shape (n,)
        ``Ts^j`` [s^j].
    a_n : ndarray, shape (n, n)
        Lifted state matrix ``A~^n`` in scaled time (entries ``n^j/j!``).
    binv_scaled : ndarray, shape (n, n)
        ``B~^-1`` in scaled time (exact rationals, rounded once).
    gain : float
        ``Ts^-n`` [1/s^n].

    """

    n: int
    ts: float
    scale: np.ndarray
    a_n: np.ndarray
    binv_scaled: np.ndarray
    gain: float

    def binv(self):
        """Return ``B^-1`` in SI units (eq. 31), shape (n, n), for analysis."""
        return self.gain * self.binv_scaled * self.scale

    def lifted_system(self):
        """
        Return the SI lifted pair ``(A^n, B)`` of eq. (25), for analysis.

        Returns
        -------
        a_l : ndarray, shape (n, n)
        b_l : ndarray, shape (n, n)

        """
        a_d, b_d, c_d = zoh_integrator(self.n, self.ts)
        a_l, b_l, _, _ = lift(a_d, b_d, c_d, 0.0, self.n)
        return a_l, b_l

    def frames(self, x_prev, x_next):
        """
        Frame outputs from the states at the frame's two ends.

        Parameters
        ----------
        x_prev, x_next : ndarray, shape (..., n)
            States ``[r, ..., r^(n-1)]`` at the frame's start and end.

        Returns
        -------
        psi : ndarray, shape (..., n)
            ``psi[..., c]`` is the output at in-frame sample ``c``.

        """
        d = x_next * self.scale - (x_prev * self.scale) @ self.a_n.T
        return (d @ self.binv_scaled.T) * self.gain


def mr_coefficients(n, ts):
    """
    Coefficients of the n-th order multirate ZOH differentiator (eq. 31).

    Parameters
    ----------
    n : int
        Order, >= 1.  The frame length is ``n`` samples.
    ts : float
        Sampling time [s].

    Returns
    -------
    MrCoefficients

    """
    n = _check_order(n)
    ts = _check_ts(ts)
    a_n, _, binv = _scaled_mr_rationals(n)
    return MrCoefficients(n=n, ts=ts,
                          scale=ts ** np.arange(n, dtype=float),
                          a_n=_to_float(a_n), binv_scaled=_to_float(binv),
                          gain=ts ** -n)


def bd_taps(n, ts):
    """
    FIR taps of ``xi_bd^n`` (eq. 12): ``psi[k] = sum_m w[m] r[k + off[m]]``.

    Parameters
    ----------
    n : int
        Order, >= 1.
    ts : float
        Sampling time [s].

    Returns
    -------
    offsets : ndarray of int, shape (L,)
        Sample offsets, from ``+lead`` down to ``-(L-1-lead)``;
        ``lead = ceil(n/2)`` is the preview the differentiator needs.
    weights : ndarray, shape (L,)
        Tap weights [1/s^n].

    """
    n = _check_order(n)
    ts = _check_ts(ts)
    poly = np.array([(-1.0) ** j * math.comb(n, j) for j in range(n + 1)])
    if n % 2:
        poly = np.convolve(poly, [0.5, 0.5])
    lead = (n + 1) // 2
    offsets = lead - np.arange(poly.size)
    return offsets, poly / ts ** n


# ---------------------------------------------------------------------------
# Batch forms.
# ---------------------------------------------------------------------------

def xi_bd(r, n, ts):
    """
    Backward differentiator ``xi_bd^n`` over a whole sampled reference.

    Outside the given samples the reference is taken to be at rest: before
    ``k = 0`` it holds ``r[0]``, after ``K-1`` it holds ``r[K-1]``.

    Parameters
    ----------
    r : array_like, shape (..., K)
        Reference samples ``r(k Ts)`` [unit].
    n : int
        Order, >= 1.
    ts : float
        Sampling time [s].

    Returns
    -------
    psi : ndarray, shape (..., K)
        Basis function [unit / s^n].

    """
    offsets, weights = bd_taps(n, ts)
    r = _check_finite('r', r)
    if r.ndim < 1 or r.shape[-1] < 1:
        raise ConfigurationError('r must have shape (..., K) with K >= 1')
    k = r.shape[-1]
    lead = int(offsets[0])
    lag = int(-offsets[-1])
    pad = [(0, 0)] * (r.ndim - 1) + [(lag, lead)]
    rp = np.pad(r, pad, mode='edge')
    psi = np.zeros(r.shape)
    for off, w in zip(offsets, weights):
        psi += w * rp[..., lag + off:lag + off + k]
    return psi


def _rest_state(x_last, n):
    rest = np.zeros(x_last.shape[:-1] + (n,))
    rest[..., 0] = x_last[..., 0]
    return rest


def xi_mr(x, n, ts):
    """
    Multirate ZOH differentiator ``xi_mr^n`` over a whole reference.

    Frame ``i`` (samples ``n*i ... n*i+n-1``) uses the states at samples
    ``n*i`` and ``n*(i+1)``.  A frame boundary beyond the last given sample
    uses the rest state ``[r[K-1], 0, ..., 0]`` (the reference holds its end
    position), which is what :class:`MrStream` emits when the stream goes
    on with rest samples after the end.

    Parameters
    ----------
    x : array_like, shape (..., K, m), m >= n
        Reference states ``[r, r', ..., r^(m-1)](k Ts)``; only columns
        ``0..n-1`` and rows at multiples of ``n`` are used.
    n : int
        Order, >= 1.
    ts : float
        Sampling time [s].

    Returns
    -------
    psi : ndarray, shape (..., K)
        Basis function [unit / s^n].

    """
    co = mr_coefficients(n, ts)
    x = _check_finite('x', x)
    if x.ndim < 2 or x.shape[-1] < n or x.shape[-2] < 1:
        raise ConfigurationError(
            'x must have shape (..., K, m) with K >= 1 and '
            'm >= n = %d, got %s' %
            (n, x.shape))
    k = x.shape[-2]
    frames = -(-k // n)
    bounds = x[..., 0:frames * n + 1:n, :n]
    if bounds.shape[-2] < frames + 1:
        bounds = np.concatenate(
            [bounds, _rest_state(x[..., -1, :], n)[..., None, :]], axis=-2)
    out = co.frames(bounds[..., :-1, :], bounds[..., 1:, :])
    return out.reshape(out.shape[:-2] + (frames * n,))[..., :k]


# ---------------------------------------------------------------------------
# Streaming forms.
# ---------------------------------------------------------------------------

class _Stream:
    """Common book-keeping of the streaming differentiators."""

    def __init__(self, n, ts, n_joints):
        self.n = _check_order(n)
        self.ts = _check_ts(ts)
        self.n_joints = integer('n_joints', n_joints)
        self.received = 0      # samples pushed so far
        self.emitted = 0       # index of the next output to be emitted

    def _sample(self, x, width):
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            x = x.reshape(self.n_joints, -1) if self.n_joints > 1 else x[None]
        if x.shape[0] != self.n_joints or x.shape[-1] < width:
            raise ConfigurationError(
                'sample must have shape (%d, >=%d), got %s' %
                (self.n_joints, width, x.shape))
        if not np.all(np.isfinite(x[:, :width])):
            raise ConfigurationError(
                'sample %d contains non-finite values'
                % self.received)
        return x


class BdStream(_Stream):
    """
    Streaming ``xi_bd^n``: one reference sample in, one output out.

    Output ``psi[k]`` is emitted when sample ``k + lead`` arrives
    (``lead = ceil(n/2)``, the least preview possible).  Before the first
    sample the reference is at rest at that sample.  ``push`` returns a
    view of an internal buffer, valid until the next call.

    Parameters
    ----------
    n : int
        Order, >= 1.
    ts : float
        Sampling time [s].
    n_joints : int
        Number of independent joints J.

    """

    def __init__(self, n, ts, n_joints=1):
        super().__init__(n, ts, n_joints)
        offsets, weights = bd_taps(self.n, self.ts)
        self.lead = int(offsets[0])
        # history[:, 0] is the newest sample, matching weights[0].
        self._weights = weights
        self._hist = np.zeros((self.n_joints, weights.size))
        self._out = np.zeros((self.n_joints, 1))
        self._empty = np.zeros((self.n_joints, 0))

    def push(self, x):
        """
        Consume reference sample ``k = received``.

        Parameters
        ----------
        x : array_like, shape (J, m) or (J,)
            Position in column 0 (further columns, derivatives, ignored).

        Returns
        -------
        psi : ndarray, shape (J, 0) or (J, 1)
            The newly defined output ``psi[emitted - 1]``, if any.

        """
        return self.consume(self._sample(x, 1))

    def consume(self, x):
        """Push a sample already validated, shape (J, >=1); see :meth:`push`."""
        r = x[:, 0]
        if self.received == 0:
            self._hist[:] = r[:, None]
        else:
            self._hist[:, 1:] = self._hist[:, :-1]
            self._hist[:, 0] = r
        self.received += 1
        if self.received <= self.lead:
            return self._empty
        np.dot(self._hist, self._weights, out=self._out[:, 0])
        self.emitted += 1
        return self._out


class MrStream(_Stream):
    """
    Streaming ``xi_mr^n``: frames of ``n`` outputs per frame boundary.

    When the state at sample ``n*(i+1)`` arrives, the ``n`` outputs of frame
    ``i`` become defined and are returned together (the least preview
    possible is one frame).  ``push`` returns a view of an internal buffer,
    valid until the next call.

    Parameters
    ----------
    n : int
        Order, >= 1.
    ts : float
        Sampling time [s].
    n_joints : int
        Number of independent joints J.

    """

    def __init__(self, n, ts, n_joints=1):
        super().__init__(n, ts, n_joints)
        self.coefficients = mr_coefficients(self.n, self.ts)
        self.lead = self.n
        co = self.coefficients
        # Precomputed: A~^n S (as a transposed right factor) and
        # Ts^-n B~^-1 (ditto), so a frame is two small products.
        self._prev_gain = (co.a_n * co.scale).T
        self._binv_gain = (co.binv_scaled * co.gain).T
        self._prev = np.zeros((self.n_joints, self.n))
        self._out = np.zeros((self.n_joints, self.n))
        self._tmp = np.zeros((self.n_joints, self.n))
        self._empty = np.zeros((self.n_joints, 0))

    def push(self, x):
        """
        Consume reference state ``k = received``.

        Parameters
        ----------
        x : array_like, shape (J, m), m >= n
            ``[r, r', ..., r^(m-1)]`` at ``k Ts``.

        Returns
        -------
        psi : ndarray, shape (J, 0) or (J, n)
            The outputs of the frame that has just become defined.

        """
        return self.consume(self._sample(x, self.n))

    def consume(self, x):
        """Push a state already validated, shape (J, >=n); see :meth:`push`."""
        k = self.received
        self.received += 1
        if k % self.n:
            return self._empty
        xn = x[:, :self.n]
        if k == 0:
            self._prev[:] = xn
            return self._empty
        np.dot(self._prev, self._prev_gain, out=self._tmp)
        np.multiply(xn, self.coefficients.scale, out=self._prev)
        self._prev -= self._tmp
        np.dot(self._prev, self._binv_gain, out=self._out)
        self._prev[:] = xn
        self.emitted += self.n
        return self._out


class SampledStream(_Stream):
    """
    The analytic derivative sampled at ``k Ts``: ``psi[k] = x[k, n]``.

    No preview: each pushed state releases its own output.  The naive
    baseline (and the paper's velocity basis).

    Parameters
    ----------
    n : int
        Derivative order, >= 1.
    ts : float
        Sampling time [s] (unused, for the common signature).
    n_joints : int
        Number of independent joints J.

    """

    def __init__(self, n, ts, n_joints=1):
        super().__init__(n, ts, n_joints)
        self.lead = 0
        self._out = np.zeros((self.n_joints, 1))

    def push(self, x):
        """Consume state ``k = received`` (J, > n); return ``psi[k]`` (J, 1)."""
        return self.consume(self._sample(x, self.n + 1))

    def consume(self, x):
        """Push a state already validated, shape (J, >n); see :meth:`push`."""
        self._out[:, 0] = x[:, self.n]
        self.received += 1
        self.emitted += 1
        return self._out


# ---------------------------------------------------------------------------
# The differentiator interface and its registry.
# ---------------------------------------------------------------------------

class Differentiator:
    """
    How a sampled-data differentiator realises ``xi^n``: the interface.

    A differentiator says, for an order ``n``, how many reference samples
    beyond ``k`` it needs before ``psi[k]`` is defined (:meth:`preview`),
    the frame width at whose boundaries theta may change (:meth:`frame`),
    how many reference derivatives ``[r, r', ...]`` it reads
    (:meth:`width`), and gives its batch form and its streaming form.  To
    add one: subclass this, implement the five methods, and add an
    instance to :data:`DIFFERENTIATORS`.  Nothing else in the package
    names a differentiator.

    Attributes
    ----------
    name : str
        Registry key (the ``differentiator`` parameter's value).
    label : str
        Human-readable name for tables and plots.

    """

    name = None
    label = None

    def preview(self, n):
        """Return the samples beyond ``k`` needed before ``psi[k]`` is defined."""
        raise NotImplementedError

    def frame(self, n):
        """Frame width [samples]: theta changes only at its multiples."""
        return 1

    def width(self, n):
        """Return how many derivatives it reads: columns ``0 .. width-1`` of x."""
        raise NotImplementedError

    def batch(self, x, n, ts):
        """``psi`` over a whole reference: x (..., K, m) -> (..., K)."""
        raise NotImplementedError

    def stream(self, n, ts, n_joints):
        """
        Return a streaming form for J joints.

        It has ``push(x)`` (validates) and ``consume(x)`` (x already
        validated, shape (J, >= width)), each returning the newly defined
        outputs (J, c), and counts ``emitted``: the outputs so far.
        """
        raise NotImplementedError

    def __repr__(self):
        """Return the registry name."""
        return '<differentiator %s>' % self.name


class MultirateZOH(Differentiator):
    """``xi_mr^n`` (eq. 31): lifted ZOH inversion, frames of n samples."""

    name = 'mr'
    label = 'multirate ZOH (mr)'

    def preview(self, n):
        """Return one frame: ``n`` samples."""
        return n

    def frame(self, n):
        """Return the lifted frame: ``n`` samples."""
        return n

    def width(self, n):
        """Return ``n``: it reads the state ``[r, ..., r^(n-1)]``."""
        return n

    def batch(self, x, n, ts):
        """See :func:`xi_mr`."""
        return xi_mr(x, n, ts)

    def stream(self, n, ts, n_joints):
        """See :class:`MrStream`."""
        return MrStream(n, ts, n_joints)


class BackwardDifference(Differentiator):
    """``xi_bd^n`` (eq. 12): the phase-compensated backward difference."""

    name = 'bd'
    label = 'backward differentiator (bd)'

    def preview(self, n):
        """Return the half-sample advance: ``ceil(n/2)`` samples."""
        return (n + 1) // 2

    def width(self, n):
        """Return 1: positions only."""
        return 1

    def batch(self, x, n, ts):
        """See :func:`xi_bd` (on column 0 of x)."""
        return xi_bd(np.asarray(x, dtype=float)[..., 0], n, ts)

    def stream(self, n, ts, n_joints):
        """See :class:`BdStream`."""
        return BdStream(n, ts, n_joints)


class Sampled(Differentiator):
    """The analytic n-th derivative sampled at ``k Ts`` (naive baseline)."""

    name = 'sampled'
    label = 'sampled derivative'

    def preview(self, n):
        """Return 0: no preview needed."""
        return 0

    def width(self, n):
        """Return ``n + 1``: it reads column ``n``."""
        return n + 1

    def batch(self, x, n, ts):
        """Column ``n`` of x, which must be finite."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1] <= n or not np.all(np.isfinite(x[..., n])):
            raise ConfigurationError(
                'x must carry a finite column for derivative order %d' % n)
        return x[..., n]

    def stream(self, n, ts, n_joints):
        """See :class:`SampledStream`."""
        return SampledStream(n, ts, n_joints)


#: The registry: name -> differentiator.  One line per differentiator.
DIFFERENTIATORS = {d.name: d for d in (
    MultirateZOH(),
    BackwardDifference(),
    Sampled(),
)}


def differentiator(name):
    """
    Return the registered differentiator called ``name``.

    Raises
    ------
    ConfigurationError
        ``name`` is not registered; the message lists the names.

    """
    if isinstance(name, Differentiator):
        return name
    try:
        return DIFFERENTIATORS[name]
    except (KeyError, TypeError):
        raise ConfigurationError(
            'differentiator must be one of %s, got %r'
            % (sorted(DIFFERENTIATORS), name)) from None
