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
Perfect tracking control (PTC): multirate inversion of the nominal plant.

Fujimoto, Hori and Kawamura, IEEE Trans. Ind. Electron. 48(3), 2001, the
reference the paper's eq. (31) cites.  Where ``xi_mr^n`` inverts the
ZOH-discretised n-th integrator, PTC inverts the ZOH-discretised *plant*
``(Phi, Gamma, C)`` of order n, lifted over a frame of n samples (input
multiplicity n): frame i's n inputs are

``u[i] = B_l^-1 (x_d[i+1] - Phi^n x_d[i])``,
``B_l = [Phi^(n-1) Gamma, ..., Phi Gamma, Gamma]``,

so a nominal plant that starts at ``x_d[0]`` is at ``x_d[i]`` at every frame
instant ``t = i n Ts`` exactly (state-exact, not only output-exact).  There
is no theta: the nominal model is the whole feedforward, which is what the
comparison with the paper's linearly parameterised basis is about.

The desired state.  ``x_d(t)`` is the state of the nominal plant whose
output is ``r(t)`` exactly.  With relative degree rho, in normal form
``[xi; eta] = [Xi; P] x`` the first rho coordinates are ``xi = [r, r',
..., r^(rho-1)]`` and the zero dynamics ``eta' = A_eta eta + B_eta xi``
(``P B = 0``: no input) are driven by the reference alone.  Their
eigenvalues are the zeros of G(s): PTC needs them stable (minimum phase),
and refuses a model that is not.  ``eta`` is propagated with the exact map
of the augmented system ``[eta; w]``, ``w = [r, ..., r'''']``, ``w' = S w``
(matrix exponential), over each piece of constant snap.  Given the
reference itself (``reference=``, what the offline loop does) the pieces
are cut at its true snap switches and ``x_d`` is exact.  From the samples
alone (what feedforward_node receives) the switches inside a sample are
reconstructed from the two samples that enclose it
(:meth:`PtcDesign.eta_between`): r .. r''' are continuous and the snap is
piecewise constant, so when the quartic of sample k does not arrive at
sample k+1 the snap switched in between, and one switch from ``s[k]`` to
``s[k+1]`` is at the instant where the jerk of the quartic of sample k
meets that of sample k+1 (checked on r .. r'' too).  That is exact for
every sample with at most one switch inside (and any on its instants).  A
sample with several switches inside (a snap pulse shorter than Ts) is
integrated along the quartic of its end sample: exact after its last
switch, and this plant's zero dynamics are fast (-16965 rad/s, 59 us), so
what comes before is forgotten by ``exp(-delta / 59 us)``, delta the time
from the last switch to the sample's end.  (Taking each sample as one
quartic, as before, left 29 % of the mode's peak in the desired state
after a switch inside a sample.)  ``C x_d = r`` and ``xi`` are exact at
every frame instant either way.

Streaming.  :class:`PtcStream` has the interface of
:class:`.feedforward.FeedforwardStream` (``push(x) -> (first, u_ff)``,
``preview``): one frame of preview, n outputs per frame boundary, like
``xi_mr^n``.  It needs the nominal model, which the
:class:`.differentiators.Differentiator` interface ``(n, ts)`` does not
carry, and it has no basis for a theta, so it is a feedforward of its own
kind (:data:`INVERSIONS`, the method ``'ptc'`` of :data:`.methods.METHODS`;
feedforward_node builds it from its ``model.*`` parameters), not a
differentiator.
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import expm, null_space

from .checks import integer, number
from .differentiators import lift
from .errors import ConfigurationError
from .plant import discretize

__all__ = ['INVERSIONS', 'PtcDesign', 'PtcStream', 'ptc_design',
           'ptc_feedforward']

#: Reference derivatives a sample carries: r, r', r'', r''', r''''.
_WIDTH = 5

#: Relative tolerance of "the quartic of sample k arrives at sample k+1".
_SAME = 1e-9


def _taylor(h):
    """Return the map of a quartic's ``[r .. r'''']`` over ``h`` seconds."""
    m = np.zeros((_WIDTH, _WIDTH))
    for i in range(_WIDTH):
        for j in range(i, _WIDTH):
            m[i, j] = h ** (j - i) / math.factorial(j - i)
    return m


def _relative_degree(a, b, c):
    """Return rho: the first j with ``C A^(j-1) B != 0`` (relative test)."""
    n = a.shape[0]
    scale = np.linalg.norm(c) * np.linalg.norm(b)
    ak = np.eye(n)
    for j in range(1, n + 1):
        markov = c @ ak @ b
        if abs(markov) > 1e-9 * scale * max(np.linalg.norm(ak), 1.0):
            return j, float(markov)
        ak = ak @ a
    raise ConfigurationError('G(s) = 0: the model has no path from u to y')


@dataclass(frozen=True)
class PtcDesign:
    """
    Precomputed PTC of one nominal model at one Ts.

    Attributes
    ----------
    n : int
        Plant order and frame length [samples].
    ts : float
        Sampling time [s].
    rho : int
        Relative degree.
    t_normal : ndarray, shape (n, n)
        ``x = T [xi; eta]``.
    eta_map, w_map : ndarray
        ``eta[k+1] = eta_map eta[k] + w_map w[k]`` over one sample.
    a_lift : ndarray, shape (n, n)
        ``Phi^n``.
    b_lift_inv : ndarray, shape (n, n)
        ``B_l^-1``.
    rest : ndarray, shape (n,)
        The rest state at position 1 (the start is at rest: ``r0 rest``).
    zeros : ndarray
        Eigenvalues of the zero dynamics (the zeros of G) [rad/s].

    """

    n: int
    ts: float
    rho: int
    t_normal: np.ndarray
    p_eta: np.ndarray
    eta_map: np.ndarray
    w_map: np.ndarray
    a_lift: np.ndarray
    b_lift: np.ndarray
    b_lift_inv: np.ndarray
    rest: np.ndarray
    zeros: np.ndarray
    augmented: np.ndarray

    def eta_step(self, eta, w, h):
        """Propagate eta over ``h`` seconds from samples w (exact map)."""
        if h == self.ts:
            return eta @ self.eta_map.T + w @ self.w_map.T
        e = expm(self.augmented * h)
        ne = self.eta_map.shape[0]
        return eta @ e[:ne, :ne].T + w @ e[:ne, ne:].T

    def eta_between(self, eta, w0, w1):
        """
        Propagate eta over one sample from its two enclosing samples alone.

        Parameters
        ----------
        eta : ndarray, shape (n - rho,)
            At the first sample.
        w0, w1 : ndarray, shape (5,)
            ``[r .. r'''']`` at the sample's start and end.

        Returns
        -------
        eta : ndarray, shape (n - rho,)
            At the end sample.
        switches : str
            ``'none'``, ``'one'`` (both exact) or ``'several'`` (along the
            end sample's quartic; see the module docstring).

        """
        ts = self.ts
        scale = np.abs(_taylor(ts)) @ (np.abs(w0) + np.abs(w1))
        tol = _SAME * scale[:4] + 1e-300

        def same(a, b):
            return bool(np.all(np.abs(a[:4] - b[:4]) <= tol))

        if same(_taylor(ts) @ w0, w1):
            return self.eta_step(eta, w0, ts), 'none'
        if w0[4] != w1[4]:
            # One switch s0 -> s1 at tau: j1 = j0 + s0 tau + s1 (ts - tau).
            tau = (w1[3] - w0[3] - w1[4] * ts) / (w0[4] - w1[4])
            if 0.0 <= tau <= ts:
                late = _taylor(tau - ts) @ w1
                if same(_taylor(tau) @ w0, late):
                    return (self.eta_step(self.eta_step(eta, w0, tau),
                                          late, ts - tau), 'one')
        return self.eta_step(eta, _taylor(-ts) @ w1, ts), 'several'

    def desired(self, w, eta):
        """Desired states ``T [xi; eta]`` from samples w (..., 5), eta."""
        xi = w[..., :self.rho]
        return np.concatenate([xi, eta], axis=-1) @ self.t_normal.T

    def frame(self, x_prev, x_next):
        """Frame inputs ``B_l^-1 (x_next - Phi^n x_prev)``, shape (..., n)."""
        return (x_next - x_prev @ self.a_lift.T) @ self.b_lift_inv.T


def ptc_design(model, ts):
    """
    Design PTC for a nominal model (any :class:`.plant.PlantModel`).

    Raises
    ------
    ConfigurationError
        The model is not minimum phase (unstable zero dynamics: an exact
        inverse would grow without bound) or its relative degree exceeds
        the five derivatives a reference sample carries.

    """
    ts = number('ts', ts, positive=True)
    a, b, c = (np.asarray(v, dtype=float) for v in model.state_space())
    n = a.shape[0]
    rho, _ = _relative_degree(a, b, c)
    if rho > _WIDTH:
        raise ConfigurationError(
            'PTC needs relative degree <= %d (r .. r\'\'\'\'), got %d'
            % (_WIDTH, rho))
    xi_rows = np.array([c @ np.linalg.matrix_power(a, j) for j in range(rho)])
    if rho < n:
        # eta: coordinates with P b = 0, completing the first rho - 1 rows
        # of Xi (which are orthogonal to b too) to an invertible map.
        perp = null_space(b[None, :])                    # (n, n-1)
        inner = xi_rows[:rho - 1] @ perp                 # (rho-1, n-1)
        comp = null_space(inner) if rho > 1 else np.eye(n - 1)
        p_eta = (perp @ comp).T                          # (n-rho, n)
    else:
        p_eta = np.zeros((0, n))
    t_inv = np.vstack([xi_rows, p_eta])
    t_normal = np.linalg.inv(t_inv)
    ne = n - rho
    a_eta = p_eta @ a @ t_normal[:, rho:]
    b_eta = p_eta @ a @ t_normal[:, :rho]
    zeros = np.linalg.eigvals(a_eta) if ne else np.zeros(0)
    if ne and not np.all(zeros.real < 0):
        raise ConfigurationError(
            'PTC needs a minimum-phase model: the zero dynamics have '
            'eigenvalues %s (zeros of G(s) with Re >= 0)'
            % np.array2string(zeros[zeros.real >= 0], precision=4))
    aug = np.zeros((ne + _WIDTH, ne + _WIDTH))
    aug[:ne, :ne] = a_eta
    aug[:ne, ne:ne + rho] = b_eta
    aug[ne:, ne:] = np.eye(_WIDTH, k=1)                   # w' = S w
    e = expm(aug * ts)
    phi, gam, _ = discretize(model, ts)
    a_l, b_l, _, _ = lift(phi, gam, c, 0.0, n)
    return PtcDesign(n=n, ts=ts, rho=rho, t_normal=t_normal, p_eta=p_eta,
                     eta_map=e[:ne, :ne].copy(), w_map=e[:ne, ne:].copy(),
                     a_lift=a_l, b_lift=b_l, b_lift_inv=np.linalg.inv(b_l),
                     rest=np.asarray(model.rest_state(1.0), dtype=float),
                     zeros=zeros, augmented=aug)


class PtcStream:
    """
    Streaming PTC for J joints with one nominal model.

    Push one reference sample ``[r, ..., r'''']`` per control period; when
    the sample at a frame boundary ``n (i+1)`` arrives, the n inputs of
    frame i are returned together (preview: one frame).  Before sample 0
    the reference is at rest there (the plant starts at its rest state).

    Parameters
    ----------
    model : PlantModel
        The nominal model.
    ts : float
        Sampling time [s].
    n_joints : int
        Number of joints J (independent, same model).
    keep_states : bool
        Keep the desired state of every frame instant in :attr:`states`
        (for tests and analysis; memory grows with the run).
    reference : optional
        The continuous-time reference the samples come from (its
        ``sequences[j]`` with ``breakpoints`` and ``evaluate``, as
        :class:`.trajectory.MultiJointReference`): eta is then integrated
        piece by piece between the true snap switches, exact whatever the
        switch instants.  Without it (feedforward_node), from the samples
        alone: the switches inside a sample are reconstructed from its two
        samples, exact with at most one per sample
        (:meth:`PtcDesign.eta_between`; counted in :attr:`switches`).
    shift : float
        The samples are the reference at ``k Ts + shift`` [s] (the
        actuation delay, half a sample, ...): where ``reference`` is cut.

    """

    def __init__(self, model, ts, n_joints=1, keep_states=False,
                 reference=None, shift=0.0):
        self.design = ptc_design(model, ts)
        #: Sample k is the reference at ``k Ts + shift`` [s].
        self.shift = float(shift)
        self.n_joints = integer('n_joints', n_joints)
        self.preview = self.design.n
        self.frame = self.design.n
        self.superframe = self.design.n
        self.width = _WIDTH
        self.received = 0
        self.emitted = 0
        self._eta = None
        self._prev = None
        self.keep_states = bool(keep_states)
        self._seqs = None
        if reference is not None:
            self._seqs = list(reference.sequences)
            if len(self._seqs) != self.n_joints:
                raise ConfigurationError(
                    'reference has %d joints, the stream %d'
                    % (len(self._seqs), self.n_joints))
        #: Desired states at the frame instants so far, (J, n) each.
        self.states = []
        #: Samples (per joint) by the switches reconstructed inside them,
        #: without ``reference``: 'none', 'one' (exact), 'several'.
        self.switches = dict(none=0, one=0, several=0)
        self._w = None
        self._empty = np.zeros((self.n_joints, 0))

    def push(self, x):
        """
        Consume the reference sample ``k = received``.

        Parameters
        ----------
        x : array_like, shape (J, 5) (or (5,) for one joint)
            The reference state at ``k Ts``: r and its first four
            derivatives.

        Returns
        -------
        first : int
            Index of the first newly available output.
        u_ff : ndarray, shape (J, c)
            ``c`` is 0 or n: the inputs of the frame just defined.

        """
        x = np.asarray(x, dtype=float)
        if x.ndim == 1 and self.n_joints == 1:
            x = x[None]
        if x.shape[0] != self.n_joints or x.ndim != 2 \
                or x.shape[1] < _WIDTH:
            raise ConfigurationError(
                'reference sample must have shape (%d, >=%d), got %s'
                % (self.n_joints, _WIDTH, x.shape))
        w = x[:, :_WIDTH]
        if not np.all(np.isfinite(w)):
            raise ConfigurationError(
                'reference sample %d contains non-finite values'
                % self.received)
        d = self.design
        k = self.received
        self.received += 1
        if k == 0:
            rest = w[:, :1] * d.rest
            self._eta = rest @ d.p_eta.T
        elif self._seqs is not None and self._eta.shape[1]:
            self._eta = self._exact_eta(k - 1, self._w)
        else:
            self._eta = self._sampled_eta(self._w, w)
        self._w = w.copy()
        out = self._empty
        first = self.emitted
        if k % d.n == 0:
            xd = d.desired(w, self._eta)
            if k == 0:
                # The rest state itself (exact), not T [xi; eta] rounded.
                xd = w[:, :1] * d.rest if not np.any(w[:, 1:]) else xd
            else:
                out = d.frame(self._prev, xd)
                self.emitted += d.n
            self._prev = xd
            if self.keep_states:
                self.states.append(xd.copy())
        return first, out

    def _sampled_eta(self, w0, w1):
        """Eta at the sample of w1, from the samples w0, w1 alone."""
        d = self.design
        if not self._eta.shape[1]:
            return self._eta
        out = np.empty_like(self._eta)
        for j in range(self.n_joints):
            out[j], kind = d.eta_between(self._eta[j], w0[j], w1[j])
            self.switches[kind] += 1
        return out

    def _exact_eta(self, k, w):
        """Eta at (k+1) Ts, piece by piece between the true switches."""
        d = self.design
        t0, t1 = k * d.ts + self.shift, (k + 1) * d.ts + self.shift
        out = np.empty_like(self._eta)
        for j, seq in enumerate(self._seqs):
            bp = np.asarray(seq.breakpoints)
            cuts = bp[(bp > t0) & (bp < t1)]
            eta, wj, t = self._eta[j], w[j], t0
            if not cuts.size:
                out[j] = d.eta_step(eta, wj, d.ts)
                continue
            for c in cuts:
                eta = d.eta_step(eta, wj, c - t)
                t = c
                wj = seq.evaluate(np.array([t]))[0]
            out[j] = d.eta_step(eta, wj, t1 - t)
        return out


def ptc_feedforward(model, ts, x, reference=None):
    """
    Batch PTC over a whole reference (the stream, run to the end).

    Parameters
    ----------
    model : PlantModel
        Nominal model.
    ts : float
        Sampling time [s].
    x : array_like, shape (J, K, 5)
        Reference samples; samples beyond K (to close the last frame) are
        the rest state at the last position.
    reference : optional
        The reference the samples come from (see :class:`PtcStream`).

    Returns
    -------
    u_ff : ndarray, shape (J, K)
    states : ndarray, shape (J, F, n)
        Desired states at the frame instants ``0, n, 2n, ...``.

    """
    x = np.asarray(x, dtype=float)
    jj, kk = x.shape[0], x.shape[1]
    s = PtcStream(model, ts, jj, keep_states=True, reference=reference)
    rest = np.zeros((jj, _WIDTH))
    rest[:, 0] = x[:, -1, 0]
    u = []
    k = 0
    while s.emitted < kk:
        _, vals = s.push(x[:, k] if k < kk else rest)
        k += 1
        if vals.shape[1]:
            u.append(vals.copy())
    return (np.concatenate(u, axis=1)[:, :kk],
            np.stack(s.states, axis=1))


#: Model-inversion feedforwards: name -> factory(model, ts, n_joints).
INVERSIONS = {'ptc': PtcStream}
