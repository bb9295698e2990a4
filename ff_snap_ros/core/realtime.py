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
Exact propagation over arbitrary intervals, and the real-time plant.

Closed forms.  For the modal model of :mod:`ff_snap_ros.core.plant`
(state ``[y_rb, y_rb', q_1, q_1', ...]``) the ZOH maps over any ``dt``,
``x(t + dt) = Phi(dt) x + Gamma(dt) u``, are evaluated in closed form,
with no matrix exponential per call:

* rigid body, ``a = c / m``: ``Phi = [[1, p1], [0, e^{-a dt}]]``,
  ``Gamma = [p2, p1] / m`` with ``p1 = -expm1(-a dt) / a`` and
  ``p2 = (dt - p1) / a`` (``p1 = dt``, ``p2 = dt^2 / 2`` without friction);
  ``p2`` by its Taylor series where ``a dt <= 1/2`` (no cancellation);
* mode i, ``s = zeta w``, ``wd = w sqrt(1 - zeta^2)``, ``E = e^{-s dt}``,
  ``S = E sin(wd dt) / wd`` (``E dt`` when ``zeta = 1``):
  ``Phi_i = [[E cos + s S, S], [-w^2 S, E cos - s S]]``,
  ``Gamma_i = g_i [W, S]`` with ``g_i = k_i / m`` and
  ``W = (1 - E cos - s S) / w^2``, by its Taylor series where
  ``w dt <= 1/2`` (there the closed form would cancel to ``w^2 dt^2 / 2``).

Each piece is a product or a sum of like-signed terms, so it keeps full
relative accuracy from 1 ns to many seconds; the tests hold it to 1e-12 of
the augmented-matrix ``expm`` of :func:`ff_snap_ros.core.plant.zoh`.

Limits.  Modes must have ``zeta <= 1`` (overdamped modes are refused: their
closed form ``W`` cancels for large ``zeta``).  A generic ``(A, B, C)`` is
not accepted: the rigid body is a Jordan block, so an eigendecomposition is
not a robust route to a modal form; give the modal parameters instead (any
object with ``m``, ``viscous``, ``k``, ``zeta`` and ``omega`` as
:class:`~ff_snap_ros.core.plant.ModalModel` has).

Real time.  :class:`RealtimePlant` is the plant of the real-time mode: J
joints, the state time in integer nanoseconds, the held input, the fine
grid of every period in a fixed ring buffer, the sample outputs y[k] (and,
for a hardware interface, the velocity and the held input at ``k Ts``) and
the counters a deadline report wants.  It does no I/O: it takes integer
nanoseconds and numpy arrays.
"""

from dataclasses import asdict, dataclass
import math

import numpy as np

from .checks import integer
from .errors import ConfigurationError
from .plant import Actuation

__all__ = ['ModalPropagator', 'RealtimeCounters', 'RealtimePlant']

# Taylor series below this argument (w dt or a dt); 16 terms are then exact
# to < 1e-18 relative, and above it the closed forms lose < 1 digit.
_SERIES_BELOW = 0.5
_TERMS = 16


def _mode_series(sigma, w2):
    """Taylor coefficients ``c_n`` of ``W(t) = t^2 sum c_n t^n``, (..., N)."""
    # E(t) = sum e_n t^n solves E'' + 2 s E' + w^2 E = 0, E(0)=0, E'(0)=1;
    # W = int_0^t E, so c_n = e_{n+1} / (n + 2).
    e = [np.zeros_like(sigma), np.ones_like(sigma)]
    for n in range(_TERMS - 1):
        e.append(-(2 * sigma * (n + 1) * e[n + 1] + w2 * e[n])
                 / ((n + 2) * (n + 1)))
    return np.stack([e[n + 1] / (n + 2) for n in range(_TERMS)], axis=-1)


def _rigid_series(a):
    """Coefficients of ``p2(t) = (t - p1) / a = t^2 sum c_n t^n``, (J, N)."""
    n = np.arange(_TERMS)
    fact = np.array([math.factorial(i + 2) for i in n], dtype=float)
    return (-a[:, None]) ** n / fact


def _powers(t):
    """Rows ``t^n``, n = 0 ... N-1, for ``t`` (D,): (D, N), by doubling."""
    pw = np.empty((t.shape[0], _TERMS))
    pw[:, 0] = 1.0
    pw[:, 1] = t
    n, tn = 2, t * t
    while n < _TERMS:                   # each power is <= 4 products
        np.multiply(pw[:, :n], tn[:, None], out=pw[:, n:2 * n])
        n, tn = 2 * n, tn * tn
    return pw


class ModalPropagator:
    """
    Exact ZOH propagation of J modal plants over arbitrary intervals.

    Vectorised over an array of intervals ``dt`` (D,) and the J joints;
    the cost of a call does not depend on the interval lengths.

    Parameters
    ----------
    models : ModalModel or sequence of ModalModel
        One model per joint, all with the same number of modes M and every
        ``zeta <= 1``.  Any object with the attributes ``m``, ``viscous``,
        ``k``, ``zeta`` and ``omega`` of a ModalModel is accepted.

    Attributes
    ----------
    n_joints : int
        J.
    order : int
        State dimension n = 2 + 2 M per joint.
    c : ndarray, shape (n,)
        Output row: ``y = c @ x``.
    c_rate : ndarray, shape (n,)
        Output-rate row: ``y' = c_rate @ x`` (the sum of the rigid-body
        and modal velocities).

    """

    def __init__(self, models):
        m, c, k, z, w = self._parameters(models)
        shape = (self.n_joints, self.modes)
        self._m = m
        self._a = c / m                              # (J,) [1/s]
        self._friction = bool(np.any(c > 0))
        self._rb_coef = _rigid_series(self._a)      # (J, N)
        self._w = w
        self._w2 = w * w
        self._sigma = z * w
        self._wd = w * np.sqrt((1.0 - z) * (1.0 + z))
        self._critical = bool(np.any(self._wd == 0))
        self._inv_wd = np.divide(1.0, self._wd, out=np.zeros(shape),
                                 where=self._wd > 0)
        self._g = k / m[:, None]
        self._mode_coef = _mode_series(self._sigma, self._w2)  # (J, M, N)
        self._series_t = _SERIES_BELOW / w          # (J, M) [s]
        self._rb_series_t = np.divide(_SERIES_BELOW, self._a,
                                      out=np.full(self.n_joints, np.inf),
                                      where=self._a > 0)
        # The series is evaluated for every t (then discarded where the
        # closed form is used); t is clipped so that its powers stay finite.
        self._clip = float(max(self._series_t.max(initial=0.0), np.where(
            self._a > 0, self._rb_series_t, 0.0).max()))
        self._mode_coef_t = self._mode_coef.reshape(-1, _TERMS).T  # (N, JM)
        self._rb_coef_t = self._rb_coef.T                           # (N, J)
        # Flat (J M,) copies for the closed forms.
        self._no_friction = self._a == 0
        self._all_friction = not np.any(self._no_friction)
        self._inv_a = np.divide(1.0, self._a, out=np.zeros(self.n_joints),
                                where=self._a > 0)
        self._neg_inv_a = -self._inv_a
        self._neg_sigma = -self._sigma.ravel()
        self._sigma_f = self._sigma.ravel()
        self._wd = self._wd.ravel()
        self._inv_wd = self._inv_wd.ravel()
        self._inv_w2 = 1.0 / self._w2.ravel()
        self._series_t = self._series_t.ravel()
        self.c = np.zeros(self.order)
        self.c[0::2] = 1.0
        self.c_rate = np.zeros(self.order)
        self.c_rate[1::2] = 1.0

    def _parameters(self, models):
        """Check the modal parameters; return m, c (J,) and k, zeta, w."""
        if hasattr(models, 'omega'):
            models = [models]
        models = list(models)
        if not models:
            raise ConfigurationError('models must hold at least one model')
        modes = {len(md.omega) for md in models}
        if len(modes) != 1:
            raise ConfigurationError(
                'models must all have the same number of modes,'
                ' got %s' % sorted(modes))
        self.n_joints = len(models)
        self.modes = modes.pop()
        self.order = 2 + 2 * self.modes
        m = np.array([float(md.m) for md in models])
        c = np.array([float(md.viscous) for md in models])
        if not np.all(np.isfinite(m) & (m > 0)):
            raise ConfigurationError('m must be finite and > 0, got %s' % m.tolist())
        if not np.all(np.isfinite(c) & (c >= 0)):
            raise ConfigurationError(
                'viscous must be finite and >= 0, got %s'
                % c.tolist())
        shape = (self.n_joints, self.modes)
        k = np.array([md.k for md in models], dtype=float).reshape(shape)
        z = np.array([md.zeta for md in models], dtype=float).reshape(shape)
        w = np.array([md.omega for md in models], dtype=float).reshape(shape)
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(w))
                and np.all(w > 0)):
            raise ConfigurationError(
                'k and omega must be finite (omega > 0), got '
                'k=%s omega=%s' % (k.tolist(), w.tolist()))
        if not np.all((z >= 0) & (z <= 1)):
            raise ConfigurationError(
                'zeta must be in [0, 1] (overdamped modes are '
                'not supported), got %s' % z.tolist())
        return m, c, k, z, w

    # -- the closed forms ----------------------------------------------------

    def _check_dt(self, dt):
        dt = np.asarray(dt, dtype=float)
        if dt.ndim > 1 or not np.all(np.isfinite(dt)) or np.any(dt < 0):
            raise ConfigurationError(
                'dt must be a finite value or 1-D array >= 0 '
                '[s], got %r' % (dt,))
        return dt

    def _pieces(self, dt):
        """Structured maps for ``dt`` (D,): rigid (D, J), modes (D, J, M)."""
        t = dt[:, None]                                    # (D, 1)
        pw = _powers(np.minimum(dt, self._clip))
        pw *= (dt * dt)[:, None]                           # t^(n+2)
        if self._friction:
            x = self._a * t                                # (D, J)
            e = np.exp(-x)
            p1 = np.expm1(-x)
            p1 *= self._neg_inv_a
            p2 = t - p1
            p2 *= self._inv_a
            if not self._all_friction:
                np.copyto(p1, t, where=self._no_friction)
            np.copyto(p2, pw @ self._rb_coef_t, where=t <= self._rb_series_t)
        else:
            p1 = np.broadcast_to(t, (dt.size, self.n_joints))
            e = np.ones_like(p1)
            p2 = 0.5 * p1 * p1
        decay = np.exp(self._neg_sigma * t)                # (D, JM)
        th = self._wd * t
        co = np.cos(th)
        co *= decay
        sn = np.sin(th)
        sn *= decay
        sn *= self._inv_wd
        if self._critical:
            np.copyto(sn, decay * t, where=self._wd == 0)
        ss = self._sigma_f * sn
        wq = 1.0 - co
        wq -= ss
        wq *= self._inv_w2
        np.copyto(wq, pw @ self._mode_coef_t, where=t <= self._series_t)
        shape = (dt.size, self.n_joints, self.modes)
        return (p1, e, p2, co.reshape(shape), sn.reshape(shape),
                ss.reshape(shape), wq.reshape(shape))

    def propagate(self, x, dt, u):
        """
        States after ``dt`` with ``u`` held: ``Phi(dt) x + Gamma(dt) u``.

        Parameters
        ----------
        x : array_like, shape (J, n)
            States now, one row per joint.
        dt : float or array_like, shape (D,)
            Intervals [s], >= 0.
        u : array_like, shape (J,)
            Held (applied) input of each joint [N].

        Returns
        -------
        ndarray, shape (J, n), or (D, J, n) for an array ``dt``

        """
        dt = self._check_dt(dt)
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.shape != (self.n_joints, self.order):
            raise ConfigurationError(
                'x must have shape %s, got %s'
                % ((self.n_joints, self.order), x.shape))
        if u.shape != (self.n_joints,):
            raise ConfigurationError(
                'u must have shape (%d,), got %s'
                % (self.n_joints, u.shape))
        out = self._propagate(x, dt.reshape(-1), u)
        return out[0] if dt.ndim == 0 else out

    def _propagate(self, x, dt, u):
        """:meth:`propagate` for checked x (J, n), dt (D,), u (J,)."""
        p1, e, p2, co, sn, ss, wq = self._pieces(dt)
        um = u / self._m
        out = np.empty((dt.shape[0], self.n_joints, self.order))
        v = x[:, 1]
        out[:, :, 0] = x[:, 0] + p1 * v + p2 * um
        out[:, :, 1] = e * v + p1 * um
        q, qd = x[:, 2::2], x[:, 3::2]
        gu = self._g * u[:, None]
        out[:, :, 2::2] = (co + ss) * q + sn * qd + wq * gu
        out[:, :, 3::2] = (co - ss) * qd + sn * (gu - self._w2 * q)
        return out

    def output(self, x, dt, u):
        """
        Output ``c @ (Phi(dt) x + Gamma(dt) u)`` after ``dt`` [unit].

        Same arguments as :meth:`propagate`; returns shape (J,), or (D, J)
        for an array ``dt``.
        """
        return self.propagate(x, dt, u) @ self.c

    def transition(self, dt):
        """
        Dense ``(Phi, Gamma)`` over ``dt``, as :func:`plant.zoh` gives them.

        Returns shapes (J, n, n) and (J, n), or (D, J, n, n) and (D, J, n)
        for an array ``dt`` (D,).  For checks and generic use; the real-time
        path uses :meth:`propagate`.
        """
        dt = self._check_dt(dt)
        p1, e, p2, co, sn, ss, wq = self._pieces(dt.reshape(-1))
        d = p1.shape[0]
        phi = np.zeros((d, self.n_joints, self.order, self.order))
        gam = np.zeros((d, self.n_joints, self.order))
        phi[:, :, 0, 0] = 1.0
        phi[:, :, 0, 1] = p1
        phi[:, :, 1, 1] = e
        gam[:, :, 0] = p2 / self._m
        gam[:, :, 1] = p1 / self._m
        for i in range(self.modes):
            r = 2 + 2 * i
            phi[:, :, r, r] = co[..., i] + ss[..., i]
            phi[:, :, r, r + 1] = sn[..., i]
            phi[:, :, r + 1, r] = -self._w2[:, i] * sn[..., i]
            phi[:, :, r + 1, r + 1] = co[..., i] - ss[..., i]
            gam[:, :, r] = self._g[:, i] * wq[..., i]
            gam[:, :, r + 1] = self._g[:, i] * sn[..., i]
        if dt.ndim == 0:
            return phi[0], gam[0]
        return phi, gam


@dataclass
class RealtimeCounters:
    """
    What a deadline report of the real-time plant needs (all integers).

    Attributes
    ----------
    inputs : int
        Inputs accepted.
    late_inputs : int
        Inputs stamped before the state time, applied from the state time.
    max_late_ns : int
        Largest such lateness [ns].
    max_input_phase_ns : int
        Largest delay of an input after the start of its period [ns]
        (0: every input arrived on the grid, as in lockstep).
    periods_completed : int
        Periods whose whole fine grid was simulated.
    periods_published : int
        Complete periods handed out by :meth:`RealtimePlant.completed`.
    periods_dropped : int
        Complete periods lost from the ring buffer before being handed out
        (:meth:`RealtimePlant.completed` called too rarely).
    periods_skipped : int
        Periods not simulated point by point because one advance spanned
        more than the ring buffer (the state is still exact).
    periods_partial : int
        Periods that began before the plant started (never complete).
    periods_without_input : int
        Complete periods in which no input arrived (the input was held).
    samples : int
        Samples y[k] measured.
    samples_missed : int
        Sample indices skipped between two measured samples.
    ticks_ignored : int
        Ticks for a sample that was measured already (timer jitter).
    commands_on_time : int
        Deterministic actuation: instants ``k Ts + D`` whose command u[k]
        had arrived.
    commands_late : int
        Instants ``k Ts + D`` (from the first command on) whose command had
        not arrived: the previous input stayed held.
    late_arrivals : int
        Commands that arrived after their instant.
    late_applied : int
        Of those, commands that acted at a later instant because no newer
        command was due (the latch takes the newest command it has).
    max_lateness_ns : int
        Largest arrival after the instant [ns].
    min_slack_ns : int
        Smallest time between an on-time command's arrival and its instant
        [ns] (-1: none yet): how much of D the loop has left.

    """

    inputs: int = 0
    late_inputs: int = 0
    max_late_ns: int = 0
    max_input_phase_ns: int = 0
    periods_completed: int = 0
    periods_published: int = 0
    periods_dropped: int = 0
    periods_skipped: int = 0
    periods_partial: int = 0
    periods_without_input: int = 0
    samples: int = 0
    samples_missed: int = 0
    ticks_ignored: int = 0
    commands_on_time: int = 0
    commands_late: int = 0
    late_arrivals: int = 0
    late_applied: int = 0
    max_lateness_ns: int = 0
    min_slack_ns: int = -1

    def as_dict(self):
        """Return the counters as a plain dict."""
        return asdict(self)


def _ns(name, value):
    """Return ``value`` as an int [ns], or raise naming ``name``."""
    if isinstance(value, (bool, np.bool_)):
        raise ConfigurationError(
            '%s must be integer nanoseconds, got %r'
            % (name, value))
    try:
        ok = int(value) == value
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ConfigurationError(
            '%s must be integer nanoseconds, got %r'
            % (name, value))
    return int(value)


def _check_realtime_options(sims):
    """Refuse the lockstep-only plant options."""
    for s in sims:
        if s.options.coulomb > 0:
            raise ConfigurationError(
                'options.coulomb must be 0 in real time '
                '(Coulomb friction is a lockstep option)')
        if s.options.delay:
            raise ConfigurationError(
                'options.delay must be off in real time '
                '(the one-sample delay is a lockstep '
                'option; use actuation_delay)')


def _period_ns(ts, substeps):
    """Return ``ts`` in whole ns, divisible by ``substeps``, or raise."""
    ts_ns = round(ts * 1e9)
    if ts_ns < 1 or abs(ts_ns - ts * 1e9) > 1e-3:
        raise ConfigurationError(
            'ts must be a whole number of nanoseconds, got '
            '%r' % (ts,))
    if ts_ns % substeps:
        raise ConfigurationError(
            'ts must be a whole number of substeps ns, got '
            'ts=%d ns, substeps=%d' % (ts_ns, substeps))
    return ts_ns


class RealtimePlant:
    """
    The plant of the real-time mode: inputs at any instant, exact outputs.

    The state of J joints is propagated exactly (:class:`ModalPropagator`)
    between input changes; time is integer nanoseconds and never moves
    back.  On the way, the true output at every fine instant
    ``k Ts + i h`` (``h = Ts / substeps``) passed is written into a ring
    buffer of ``capacity`` periods, from which :meth:`completed` hands out
    every complete period once.  :meth:`sample` gives y[k], the output at
    ``k Ts`` exactly, measured with the :class:`~.plant.PlantSimulator`
    semantics (quantisation, seeded noise per joint); :meth:`true_state`
    the output, its rate and the held input at ``k Ts``.  Memory is fixed at
    construction and the work per fine point does not depend on the run
    length.

    Parameters
    ----------
    plants : JointPlants
        The J joints, e.g. from :func:`~.plant.joint_plants`: their models,
        initial states, ``ts``, ``substeps``, saturation, quantisation and
        noise are used; their own states are left alone.  Coulomb friction
        and the one-sample delay are lockstep options and are refused.
    capacity : int
        Periods kept in the ring buffer, >= 2 (default 16).
    actuation_delay : float or None
        None (act on arrival): an input acts from the instant it arrives
        (:meth:`input`), as a drive that writes whatever it is sent.  A
        number D [s] (deterministic actuation): command u[k] acts on
        exactly ``[k Ts + D, (k+1) Ts + D)`` (:meth:`command`), as a drive
        with synchronous outputs; the input is then a ZOH on a fixed grid,
        the one the feedforward is designed for.

    Notes
    -----
    Not started, the plant sits at its initial state; the first
    :meth:`input`, :meth:`advance`, :meth:`sample` or :meth:`tick` starts it
    at its instant (or call :meth:`start`).  A period that begins before
    the start is partial and never handed out.  Before the start the output
    is taken as the initial one.

    """

    def __init__(self, plants, capacity=16, actuation_delay=None):
        self.plants = plants
        _check_realtime_options(plants.sims)
        self.propagator = ModalPropagator([s.model for s in plants.sims])
        self.n_joints = len(plants.sims)
        self.substeps = int(plants.substeps)
        self.ts_ns = _period_ns(plants.ts, self.substeps)
        self.h_ns = self.ts_ns // self.substeps
        self.capacity = integer('capacity', capacity, minimum=2)
        #: None: each input acts from its arrival (:meth:`input`); else the
        #: :class:`~.plant.Actuation` of :meth:`command`.
        self.actuation = (None if actuation_delay is None
                          else Actuation(plants.ts, actuation_delay))
        self._allocate()
        self.reset()

    def _allocate(self):
        """Preallocate the ring, the interval scratch, state and commands."""
        n, r, jj = self.substeps, self.capacity, self.n_joints
        self._values = np.zeros((r, n, jj))
        # Output rate and held input at each period's start (fine point 0).
        self._rate0 = np.zeros((r, jj))
        self._u0 = np.zeros((r, jj))
        self._period = np.full(r, -1, dtype=np.int64)
        self._fill = np.zeros(r, dtype=np.int64)
        self._got_input = np.zeros(r, dtype=bool)
        self._steps_ns = np.arange(r * n + 1, dtype=np.int64) * self.h_ns
        self._dt = np.empty(r * n + 1)
        self._dt_ns = np.empty(r * n + 1, dtype=np.int64)
        self.x = np.zeros((jj, self.propagator.order))
        self.u = np.zeros(jj)
        # Commands waiting for their instant, by sample index modulo the
        # slots: at most whole + 2 can be due (u[k] needs y[k]).
        slots = (self.actuation.whole + 3) if self.actuation else 1
        self._cmd_k = np.full(slots, -1, dtype=np.int64)
        self._cmd_u = np.zeros((slots, jj))
        self._late_u = np.zeros(jj)

    # -- state ---------------------------------------------------------------

    def reset(self, seed=None):
        """Return to the initial state, not started, empty, counters 0."""
        self.plants.reset(seed=seed)
        self._x0 = np.array([s.x for s in self.plants.sims])
        self.x[:] = self._x0
        self.u[:] = 0.0
        self.t_ns = None           # state time [ns]; None: not started
        self.t0_ns = None          # start time [ns]
        self.k = None              # last sample measured
        self._period[:] = -1
        self._fill[:] = 0
        self._got_input[:] = False
        self._next = 0             # first period not yet handed out
        self._last_complete = -1   # last complete period
        self._cmd_k[:] = -1        # no command waiting
        self._latch_k = None       # the command whose instant is next
        self._applied_k = -1       # the command acting now
        self._late_k = -1          # the newest late command ...
        self._late_pending = False  # ... and whether it still waits
        self._first_k = None       # the first command received
        self.counters = RealtimeCounters()

    @property
    def started(self):
        """Return whether the plant runs (has a state time)."""
        return self.t_ns is not None

    def outputs(self):
        """Return the true outputs at the state time, shape (J,)."""
        return self.x @ self.propagator.c

    def start(self, t_ns):
        """Start the plant at ``t_ns`` [ns] (at its initial state)."""
        t_ns = _ns('t_ns', t_ns)
        if self.started:
            raise ValueError('t_ns: the plant started already at %d ns'
                             % self.t0_ns)
        self.t_ns = self.t0_ns = t_ns
        if t_ns % self.ts_ns:
            self.counters.periods_partial += 1
        if self.actuation is not None:
            # The first instant k Ts + D (k >= 0) at or after the start.
            self._latch_k = max(0, -(-(t_ns - self.actuation.delay_ns)
                                     // self.ts_ns))

    def instant_ns(self, k):
        """Return the instant ``k Ts + D`` [ns] at which u[k] acts."""
        return k * self.ts_ns + self.actuation.delay_ns

    # -- time ----------------------------------------------------------------

    def input(self, t_ns, u):
        """
        Apply input ``u`` arriving at ``t_ns``: propagate there, then hold u.

        Parameters
        ----------
        t_ns : int
            Arrival instant [ns].  Before the state time (late), ``u`` is
            applied from the state time and the event counted.
        u : array_like, shape (J,)
            Command of each joint [N], finite; saturated as
            :meth:`PlantSimulator.applied_input` does.

        Returns
        -------
        int
            The instant [ns] from which ``u`` is applied.

        """
        t_ns = _ns('t_ns', t_ns)
        if self.actuation is not None:
            raise ValueError('input: this plant actuates deterministically; '
                             'send commands with command(k, t_ns, u)')
        u = self._checked(u)
        c = self.counters
        if not self.started:
            self.start(t_ns)
        if t_ns < self.t_ns:
            c.late_inputs += 1
            c.max_late_ns = max(c.max_late_ns, self.t_ns - t_ns)
        else:
            self.advance(t_ns)
        self._apply(u)
        return self.t_ns

    def _checked(self, u):
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.size != self.n_joints or not np.all(np.isfinite(u)):
            raise ValueError('u must be %d finite values, got %r'
                             % (self.n_joints, u.tolist()))
        return u

    def command(self, k, t_ns, u):
        """
        Take command u[k], arriving at ``t_ns``, for its instant ``k Ts + D``.

        Deterministic actuation only.  A command that arrives by its instant
        waits for it and then acts for exactly one period.  One that arrives
        after it is late: the previous input stayed held at the instant
        (counted in ``commands_late``), and the late command acts from the
        next instant, unless the command due there has arrived
        (``late_applied``), as a drive latches the newest command at its
        synchronisation instant.

        Parameters
        ----------
        k : int
            Sample index of the command.
        t_ns : int
            Arrival instant [ns].
        u : array_like, shape (J,)
            Command of each joint [N], finite; saturated as
            :meth:`PlantSimulator.applied_input` does.

        Returns
        -------
        bool
            Whether the command arrived by its instant.

        Raises
        ------
        ValueError
            Not a deterministic plant; ``k`` older than the command acting
            or further ahead than the commands still to act can be.

        """
        k, t_ns = _ns('k', k), _ns('t_ns', t_ns)
        if self.actuation is None:
            raise ValueError('command: this plant acts on arrival; send '
                             'inputs with input(t_ns, u)')
        u = self._checked(u)
        self.advance(t_ns)               # starts the plant if need be
        slots = self._cmd_k.size
        if k < self._applied_k or k >= self._latch_k + slots:
            raise ValueError(
                'k: command for sample %d, but sample %d acts and at most '
                '%d can wait' % (k, self._applied_k, slots))
        if self._first_k is None:
            self._first_k = k
        c = self.counters
        if k >= self._latch_k:
            slack = self.instant_ns(k) - t_ns
            c.min_slack_ns = (slack if c.min_slack_ns < 0
                              else min(c.min_slack_ns, slack))
            self._cmd_k[k % slots] = k
            self._cmd_u[k % slots] = u
            return True
        self._late(k, t_ns, u)
        return False

    def _late(self, k, t_ns, u):
        """
        Take u[k] arriving after its instant: the newest late one waits.

        Also a second command for the sample acting, as when a command is
        taken for the newest measurement but answered the one before.
        """
        c = self.counters
        c.late_arrivals += 1
        c.max_lateness_ns = max(c.max_lateness_ns,
                                t_ns - self.instant_ns(k))
        self._late_k = k
        self._late_u[:] = u
        self._late_pending = True

    def _latch(self, k):
        """At the instant of u[k] (the state is there): apply what is due."""
        c = self.counters
        slot = k % self._cmd_k.size
        if self._cmd_k[slot] == k:
            self._cmd_k[slot] = -1
            self._applied_k = k
            self._late_pending &= self._late_k > k
            c.commands_on_time += 1
            self._apply(self._cmd_u[slot])
            return
        if self._first_k is None or k < self._first_k:
            return                      # before the loop's first command
        c.commands_late += 1
        if self._late_pending:
            self._late_pending = False
            self._applied_k = max(self._applied_k, self._late_k)
            c.late_applied += 1
            self._apply(self._late_u)

    def _apply(self, u):
        """Hold ``u`` from the state time on (saturated), and count it."""
        c = self.counters
        at = self.t_ns
        for j, s in enumerate(self.plants.sims):
            self.u[j] = s.applied_input(u[j])
        c.inputs += 1
        period = at // self.ts_ns
        c.max_input_phase_ns = max(c.max_input_phase_ns,
                                   at - period * self.ts_ns)
        slot = period % self.capacity
        if self._period[slot] != period:
            self._open(period, slot)
        self._got_input[slot] = True

    def advance(self, t_ns):
        """
        Propagate to ``t_ns`` [ns] with the held input; record the fine grid.

        Every fine instant in [state time, ``t_ns``) is recorded.  An
        instant at or before the state time changes nothing.

        Returns
        -------
        int
            Number of fine points recorded.

        """
        t_ns = _ns('t_ns', t_ns)
        if not self.started:
            self.start(t_ns)
            return 0
        if self.actuation is None:
            return self._advance_held(t_ns)
        count = 0
        while True:
            at = self.instant_ns(self._latch_k)
            if at >= t_ns:
                return count + self._advance_held(t_ns)
            count += self._advance_held(at)
            self._latch(self._latch_k)
            self._latch_k += 1

    def _advance_held(self, t_ns):
        """Propagate to ``t_ns`` with the held input; record the fine grid."""
        if t_ns <= self.t_ns:
            return 0
        h, n, r = self.h_ns, self.substeps, self.capacity
        p0 = -(-self.t_ns // h)             # first fine index >= state time
        p1 = -(-t_ns // h)                  # first fine index >= t_ns
        keep = ((p1 - 1) // n - r + 1) * n  # older points cannot be kept
        if p0 < keep:
            self._jump(keep * h, p0)
            p0 = keep
        count = p1 - p0
        dt_ns = self._dt_ns[:count + 1]
        np.add(self._steps_ns[:count + 1], p0 * h - self.t_ns, out=dt_ns)
        dt_ns[count] = t_ns - self.t_ns
        dt = np.divide(dt_ns, 1e9, out=self._dt[:count + 1])
        xs = self.propagator._propagate(self.x, dt, self.u)
        y = xs[:count] @ self.propagator.c          # (count, J)
        self.x[:] = xs[count]
        self.t_ns = t_ns
        done = 0
        while done < count:
            p = p0 + done
            period, i = divmod(p, n)
            take = min(n - i, count - done)
            slot = period % r
            if self._period[slot] != period:
                self._open(period, slot)
            self._values[slot, i:i + take] = y[done:done + take]
            if i == 0:                      # the period's start, k Ts
                np.dot(xs[done], self.propagator.c_rate,
                       out=self._rate0[slot])
                self._u0[slot] = self.u
            self._fill[slot] += take
            if self._fill[slot] == n:
                self._complete(period, slot)
            done += take
        return count

    def _jump(self, to_ns, p0):
        """Move the state to ``to_ns`` (a period start) unrecorded."""
        n = self.substeps
        first = p0 // n                     # the period under way
        slot = first % self.capacity
        if p0 % n and not (self._period[slot] == first
                           and self._fill[slot] == p0 % n):
            first += 1                      # partial anyway: not counted
        self.counters.periods_skipped += to_ns // self.ts_ns - first
        dt = np.array([(to_ns - self.t_ns) / 1e9])
        self.x[:] = self.propagator._propagate(self.x, dt, self.u)[0]
        self.t_ns = to_ns

    def _open(self, period, slot):
        """Start writing ``period`` into ``slot`` of the ring."""
        if (self._fill[slot] == self.substeps
                and self._period[slot] >= self._next):
            self.counters.periods_dropped += 1
        self._period[slot] = period
        self._fill[slot] = 0
        self._got_input[slot] = False

    def _complete(self, period, slot):
        c = self.counters
        c.periods_completed += 1
        if not self._got_input[slot]:
            c.periods_without_input += 1
        self._last_complete = period

    def completed(self):
        """
        Hand out every complete period not handed out yet, oldest first.

        Returns
        -------
        list of (int, ndarray)
            ``(k, values)`` with the true output at ``k Ts + i h``,
            values shape (substeps, J), a copy.

        """
        out = []
        first = max(self._next, self._last_complete - self.capacity + 1)
        c = self.counters
        # Complete periods too old to hand out but not yet overwritten.
        c.periods_dropped += int(np.count_nonzero(
            (self._period >= self._next) & (self._period < first)
            & (self._fill == self.substeps)))
        for period in range(first, self._last_complete + 1):
            slot = period % self.capacity
            if (self._period[slot] == period
                    and self._fill[slot] == self.substeps):
                out.append((period, self._values[slot].copy()))
        self._next = self._last_complete + 1
        c.periods_published += len(out)
        return out

    # -- samples -------------------------------------------------------------

    def true_state(self, k):
        """
        Return the output, its rate and the held input at ``k Ts`` exactly.

        Propagates to ``k Ts`` if the state is earlier; if it is later (an
        input arrived after ``k Ts``), the values recorded at the period's
        start are used.  The input is the one held from ``k Ts`` on (an
        input arriving exactly then counts); before the start it is 0.

        Returns
        -------
        position, velocity, effort : ndarray, shape (J,)
            True output [unit], ``y'`` [unit/s] and the applied (saturated)
            input [N].

        """
        k = _ns('k', k)
        t_k = k * self.ts_ns
        self.advance(t_k)
        if t_k == self.t_ns:
            return self.outputs(), self.x @ self.propagator.c_rate, \
                self.u.copy()
        if t_k < self.t0_ns:
            return self._x0 @ self.propagator.c, \
                self._x0 @ self.propagator.c_rate, np.zeros(self.n_joints)
        slot = k % self.capacity
        if self._period[slot] != k or self._fill[slot] < 1:
            raise ValueError('k: sample %d is older than the %d periods '
                             'kept' % (k, self.capacity))
        return self._values[slot, 0].copy(), self._rate0[slot].copy(), \
            self._u0[slot].copy()

    def true_sample(self, k):
        """Return the true output at ``k Ts`` exactly, shape (J,)."""
        return self.true_state(k)[0]

    def sample(self, k):
        """
        Measure y[k]: the output at ``k Ts``, quantised, with seeded noise.

        ``k`` must be later than the last sample measured.

        Returns
        -------
        y_true, y_measured : ndarray, shape (J,)

        """
        k = _ns('k', k)
        if self.k is not None and k <= self.k:
            raise ValueError('k must be > %d (the last sample), got %d'
                             % (self.k, k))
        y = self.true_sample(k)
        c = self.counters
        if self.k is not None:
            c.samples_missed += k - self.k - 1
        self.k = k
        c.samples += 1
        meas = np.array([s.measure(v) for s, v in zip(self.plants.sims, y)])
        return y, meas

    def tick(self, t_ns):
        """
        Handle the sample timer firing at ``t_ns``: measure y[t_ns // Ts].

        Returns
        -------
        (k, y_measured) or None
            None if sample k was measured already (jitter, counted).

        """
        t_ns = _ns('t_ns', t_ns)
        k = t_ns // self.ts_ns
        if self.k is not None and k <= self.k:
            self.counters.ticks_ignored += 1
            return None
        return k, self.sample(k)[1]
