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
The multi-modal motion system (eq. 3) and its exact sampled-data simulation.

Model.  ``G(s) = 1/(m s^2) + sum_i k_i / (m (s^2 + 2 zeta_i w_i s + w_i^2))``
in modal state-space form with state
``[y_rb, y_rb', q_1, q_1', ..., q_n, q_n']`` and output
``y = y_rb + sum_i q_i``.  The paper's two-inertia setup (section 4.1) is the
default: m = 0.0004, k = -1, zeta = 0.01, w = 2 pi 54 rad/s.

Integration.  The control input is held (ZOH) over each control period Ts
and the state propagated by the matrix exponential of the augmented matrix
``[[A, B], [0, 0]]``.  The continuous-time output at ``k Ts + i h``
(``h = Ts / substeps``) is ``C e^{A i h} x_k + C Gamma(i h) u_k`` with each
substep map computed directly from ``expm`` (never by repeated
multiplication), so the result at shared instants does not depend on the
substep count beyond rounding.  There is no Euler step anywhere.

Options (all off by default), see :class:`PlantOptions`.
"""

from dataclasses import dataclass, field
import functools
import math

import numpy as np
from scipy.linalg import expm

from . import paper
from .checks import integer, number, per_joint
from .errors import ConfigurationError

#: Longest actuation delay, in control periods.
MAX_DELAY_PERIODS = 4

__all__ = ['Actuation', 'JointPlants', 'ModalModel', 'PLANT_MODELS', 'PlantModel',
           'PlantOptions', 'PlantSimulator', 'StateSpaceModel', 'discretize',
           'frequency_response', 'frequency_response_d', 'inverse_series',
           'joint_plants', 'plant_model', 'snap_coefficient', 'zoh']


class PlantModel:
    """
    What a plant model provides: the interface the package relies on.

    The simulator, the physical theta of the feedforward, the controller's
    nominal mass, the frequency responses and the nodes use only these
    members, so a new model (a subclass registered in
    :data:`PLANT_MODELS`) plugs in without changing any of them.  A model
    is a frozen dataclass whose fields are its parameters (their
    ``metadata['doc']`` describes them; the nodes' parameter tables are
    generated from the fields).

    Subclasses implement :meth:`state_space` and :meth:`scaled`; the rest
    has generic defaults derived from the state space, which a subclass
    may replace by closed forms.
    """

    #: Registry key: the ``model.type`` parameter's value.
    kind = None

    def state_space(self):
        """Continuous-time ``(A, B, C)``, shapes (n, n), (n,), (n,)."""
        raise NotImplementedError

    def scaled(self, mass=1.0, frequency=1.0):
        """Return a copy with inertia x ``mass`` and modes x ``frequency``."""
        raise NotImplementedError

    @property
    def order(self):
        """Return the state dimension n."""
        return self.state_space()[0].shape[0]

    @property
    def mass(self):
        """Return the rigid-body mass [kg]: the s^2 term of 1/G(s)."""
        return float(self.inverse_series(3)[2])

    def frequency_response(self, w):
        """``G_c(j w)`` for ``w`` [rad/s] of any shape."""
        a, b, c = self.state_space()
        w = np.asarray(w, dtype=float)
        eye = np.eye(a.shape[0])
        out = np.array([c @ np.linalg.solve(1j * wi * eye - a, b)
                        for wi in w.reshape(-1)])
        return out.reshape(w.shape)

    def inverse_series(self, count):
        """``c_0 .. c_{count-1}`` of ``1/G(s) = sum c_n s^n`` near s = 0."""
        return inverse_series(*self.state_space(), count)

    def physical_theta(self, orders):
        """
        Return the physical feedforward parameters, one per order.

        Order n gets the s^n coefficient of ``1/G(s)``: the feedforward
        ``sum_n theta_n s^n r`` then inverts G up to that order.
        """
        series = self.inverse_series(max(orders) + 1)
        return np.array([series[o] for o in orders])

    def friction_input(self):
        """Return the input vector (n,) of friction: where the actuator acts."""
        return np.asarray(self.state_space()[1], dtype=float).copy()

    def velocity_row(self):
        """Return the row (n,) of the velocity Coulomb friction opposes."""
        a, b, c = self.state_space()
        return c @ a

    def rest_state(self, position):
        """
        Return the state at rest at ``position``: ``A x = 0``, ``C x = p``.

        The rigid-body direction, the null space of A, found by an SVD of
        the balanced A (so that stiff and slow states are treated alike;
        the velocities of the result are zero to about 1e-14 relative).
        """
        from scipy.linalg import matrix_balance
        a, b, c = self.state_space()
        a_bal, (scale, _) = matrix_balance(a, separate=True, permute=False)
        _, sv, vt = np.linalg.svd(a_bal)
        v = vt[-1] * scale
        if sv[-1] > 1e-9 * max(sv[0], 1.0) or abs(c @ v) < 1e-12:
            raise ConfigurationError(
                'the model has no rigid-body mode to rest at a position')
        return float(position) * v / (c @ v)


def inverse_series(a, b, c, count):
    """
    Taylor coefficients of ``1/G(s)`` at s = 0, ``G = C (sI - A)^-1 B``.

    From the transfer function ``num/den``: ``1/G = den/num``, expanded in
    ascending powers by the recursion ``c_k n_0 = d_k - sum n_i c_{k-i}``
    (``num(0) != 0``: no zero at the origin).

    Returns
    -------
    ndarray, shape (count,)

    """
    from scipy import signal
    num, den = signal.ss2tf(np.asarray(a, float),
                            np.asarray(b, float).reshape(-1, 1),
                            np.asarray(c, float).reshape(1, -1), 0.0)
    num = np.trim_zeros(np.atleast_2d(num)[0], 'f')[::-1]   # ascending
    den = np.asarray(den, float)[::-1]
    if num.size == 0 or num[0] == 0:
        raise ConfigurationError('G(s) has a zero at s = 0')
    out = np.zeros(count)
    for k in range(count):
        acc = den[k] if k < den.size else 0.0
        for i in range(1, min(k, num.size - 1) + 1):
            acc -= num[i] * out[k - i]
        out[k] = acc / num[0]
    return out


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
        raise ConfigurationError('m must be finite and > 0, got %r' % (m,))
    if k.shape != omega.shape:
        raise ConfigurationError('k and omega must have the same length')
    if not (np.all(np.isfinite(omega)) and np.all(omega > 0)):
        raise ConfigurationError('omega must be finite and > 0')
    if not np.all(np.isfinite(k)):
        raise ConfigurationError('k must be finite')
    # The product form of eq. (8), evaluated as written.
    num = sum(k[i] * np.prod(np.delete(omega, i) ** 2) for i in range(k.size))
    return float(-m * num / np.prod(omega ** 2))


def _doc(text, **limits):
    """Field metadata: a description (with units) and optional limits."""
    return dict(doc=text, **limits)


@dataclass(frozen=True)
class ModalModel(PlantModel):
    """
    Rigid body plus flexible modes, eq. (3).

    Parameters
    ----------
    m : float
        Total mass (inertia) [kg], > 0.
    k : tuple of float
        Mode gains; each must be -1 or +1 unless ``allow_any_gain``.
    zeta : tuple of float
        Damping ratios, >= 0.
    omega : tuple of float
        Resonance frequencies [rad/s], > 0.
    viscous : float
        Viscous friction on the rigid mode [N s/m], >= 0: the rigid part
        becomes ``1/(m s^2 + c s)``.
    allow_any_gain : bool
        Accept any finite mode gain (e.g. from identification).

    """

    kind = 'modal'

    m: float = field(default=paper.MODAL['m'],
                     metadata=_doc('Total mass [kg].', low=0.0, high=1e9))
    k: tuple = field(default=paper.MODAL['k'], metadata=_doc(
        'Mode gains (+-1 unless allow_any_gain).', low=-1e6, high=1e6))
    zeta: tuple = field(default=paper.MODAL['zeta'],
                        metadata=_doc('Mode damping ratios [-].', low=0.0,
                                      high=100.0))
    omega: tuple = field(default=paper.MODAL['omega'],
                         metadata=_doc('Mode frequencies [rad/s].',
                                       low=0.0, high=1e9))
    viscous: float = field(default=0.0, metadata=_doc(
        'Viscous friction on the rigid mode [N s/m].', low=0.0, high=1e9))
    allow_any_gain: bool = field(default=False, metadata=_doc(
        'Accept mode gains other than +-1 (e.g. identified).'))

    def __post_init__(self):
        """Validate and normalise the parameters."""
        object.__setattr__(self, 'm', number('m', self.m, positive=True))
        object.__setattr__(self, 'viscous', number(
            'viscous', self.viscous, nonnegative=True))
        lists = {}
        for name in ('k', 'zeta', 'omega'):
            vals = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if vals.ndim != 1:
                raise ConfigurationError('%s must be a flat sequence' % name)
            lists[name] = vals
        sizes = {len(v) for v in lists.values()}
        if len(sizes) != 1:
            raise ConfigurationError(
                'k, zeta and omega must have the same length, '
                'got %s' % {n: len(v) for n, v in lists.items()})
        for name, vals in lists.items():
            if not np.all(np.isfinite(vals)):
                raise ConfigurationError(
                    '%s must be finite, got %s'
                    % (name, vals.tolist()))
        if np.any(lists['zeta'] < 0):
            raise ConfigurationError(
                'zeta must be >= 0, got %s'
                % lists['zeta'].tolist())
        if np.any(lists['omega'] <= 0):
            raise ConfigurationError(
                'omega must be > 0, got %s'
                % lists['omega'].tolist())
        if not self.allow_any_gain and not np.all(
                np.isin(lists['k'], (-1.0, 1.0))):
            raise ConfigurationError(
                'k must be -1 or +1 (set allow_any_gain for '
                'other values), got %s' %
                lists['k'].tolist())
        for name, vals in lists.items():
            object.__setattr__(self, name, tuple(float(v) for v in vals))

    @property
    def modes(self):
        """Return the number of flexible modes."""
        return len(self.k)

    @property
    def order(self):
        """State dimension ``2 + 2 * modes``."""
        return 2 + 2 * self.modes

    @property
    def mass(self):
        """Return the total mass m [kg]."""
        return self.m

    def frequency_response(self, w):
        """``G_c(j w)`` in closed form, for ``w`` [rad/s] of any shape."""
        w = np.asarray(w, dtype=float)
        s = 1j * w
        g = 1.0 / (self.m * s * s + self.viscous * s)
        for k, z, om in zip(self.k, self.zeta, self.omega):
            g = g + k / (self.m * (s * s + 2 * z * om * s + om * om))
        return g

    def physical_theta(self, orders):
        """
        Return the paper's physical theta: viscous c, mass m and D.

        Order 1 gets ``c``, order 2 ``m``, order 4 ``D`` of eq. (8) in its
        product form; any other order 0 (the damping-dependent odd terms
        of ``1/G`` are not parameters of the paper's basis).
        """
        values = {1: float(self.viscous), 2: float(self.m),
                  4: snap_coefficient(self.m, self.k, self.omega)}
        return np.array([values.get(o, 0.0) for o in orders])

    def friction_input(self):
        """Return ``e_1 / m``: friction acts on the rigid mode."""
        bf = np.zeros(self.order)
        bf[1] = 1.0 / self.m
        return bf

    def velocity_row(self):
        """Return the row of the rigid-body velocity, state 1."""
        row = np.zeros(self.order)
        row[1] = 1.0
        return row

    def rest_state(self, position):
        """Return the rest state: ``y_rb = position``, all else 0."""
        x0 = np.zeros(self.order)
        x0[0] = position
        return x0

    def scaled(self, mass=1.0, frequency=1.0):
        """Return a mismatched copy: m times ``mass``, w_i times ``frequency``."""
        return ModalModel(m=self.m * mass, k=self.k, zeta=self.zeta,
                          omega=tuple(w * frequency for w in self.omega),
                          viscous=self.viscous,
                          allow_any_gain=self.allow_any_gain)

    def state_space(self):
        """Continuous-time ``(A, B, C)``, shapes (n, n), (n,), (n,)."""
        n = self.order
        a = np.zeros((n, n))
        b = np.zeros(n)
        c = np.zeros(n)
        a[0, 1] = 1.0
        a[1, 1] = -self.viscous / self.m
        b[1] = 1.0 / self.m
        c[0] = 1.0
        for i, (k, z, w) in enumerate(zip(self.k, self.zeta, self.omega)):
            r = 2 + 2 * i
            a[r, r + 1] = 1.0
            a[r + 1, r] = -w * w
            a[r + 1, r + 1] = -2 * z * w
            b[r + 1] = k / self.m
            c[r] = 1.0
        return a, b, c

    def transfer_function(self):
        """Numerator and denominator of G(s), highest power first."""
        den_rb = np.array([self.m, self.viscous, 0.0])
        dens = [np.array([1.0, 2 * z * w, w * w])
                for z, w in zip(self.zeta, self.omega)]
        den = den_rb
        for d in dens:
            den = np.polymul(den, d)
        num = np.array([1.0])
        for d in dens:
            num = np.polymul(num, d)
        for i, k in enumerate(self.k):
            term = den_rb * (k / self.m)
            for j, d in enumerate(dens):
                if j != i:
                    term = np.polymul(term, d)
            num = np.polyadd(num, term)
        return num, den


@dataclass(frozen=True)
class StateSpaceModel(PlantModel):
    """
    Any single-input plant with a rigid-body mode, as ``(A, B, C)``.

    For models that are not in modal form, e.g. a chain of masses and
    springs in physical coordinates.  It must have a rigid-body mode (a
    double pole at s = 0, so that it can rest at any position) and no zero
    at s = 0.  Physical theta, the mass and the rest state come from the
    generic :class:`PlantModel` members.

    Parameters
    ----------
    a : tuple of float
        A, row-major, n*n values.
    b, c : tuple of float
        B and C, n values each.

    """

    kind = 'state_space'

    a: tuple = field(default=(0.0, 1.0, 0.0, 0.0), metadata=_doc(
        'State-space A, row-major (n*n values).', low=-1e15, high=1e15))
    b: tuple = field(default=(0.0, 1.0 / paper.MODAL['m']), metadata=_doc(
        'State-space B (n values).', low=-1e15, high=1e15))
    c: tuple = field(default=(1.0, 0.0), metadata=_doc(
        'State-space C (n values).', low=-1e15, high=1e15))

    def __post_init__(self):
        """Validate the shapes, finiteness and the rigid-body mode."""
        b = np.asarray(self.b, dtype=float).reshape(-1)
        n = b.size
        a = np.asarray(self.a, dtype=float).reshape(-1)
        c = np.asarray(self.c, dtype=float).reshape(-1)
        if n == 0 or a.size != n * n or c.size != n:
            raise ConfigurationError(
                'a must have n*n values and b, c n values each, got %d, %d, '
                '%d' % (a.size, b.size, c.size))
        for name, v in (('a', a), ('b', b), ('c', c)):
            if not np.all(np.isfinite(v)):
                raise ConfigurationError('%s must be finite' % name)
            object.__setattr__(self, name, tuple(float(x) for x in v))
        self.rest_state(1.0)
        if not self.mass > 0:
            raise ConfigurationError(
                'the rigid-body mass (s^2 term of 1/G) must be > 0, got %r'
                % self.mass)

    def state_space(self):
        """Continuous-time ``(A, B, C)``."""
        n = len(self.b)
        return (np.array(self.a).reshape(n, n), np.array(self.b),
                np.array(self.c))

    def scaled(self, mass=1.0, frequency=1.0):
        """
        Inertia times ``mass``; time scaled so every mode is ``frequency`` x.

        ``G'(s) = G(s/f) / (f^2 mass)``: ``A -> f A``, ``B -> B/(f mass)``.
        The rigid body keeps ``1/(m mass s^2)``, every mode frequency is
        multiplied by f with its damping ratio kept (viscous damping is
        multiplied by f as well).
        """
        mass = number('mass', mass, positive=True)
        f = number('frequency', frequency, positive=True)
        a, b, c = self.state_space()
        return StateSpaceModel(a=tuple((f * a).reshape(-1)),
                               b=tuple(b / (f * mass)), c=tuple(c))


#: The plant models a node can be configured with (``model.type``).
PLANT_MODELS = {cls.kind: cls for cls in (ModalModel, StateSpaceModel)}


def plant_model(kind, **fields):
    """Build the registered model ``kind`` from its fields (or raise)."""
    try:
        cls = PLANT_MODELS[kind]
    except (KeyError, TypeError):
        raise ConfigurationError('model type must be one of %s, got %r'
                                 % (sorted(PLANT_MODELS), kind)) from None
    return cls(**fields)


def frequency_response(model, w):
    """``G_c(j w)`` of any :class:`PlantModel`, for ``w`` [rad/s]."""
    return model.frequency_response(w)


@functools.lru_cache(maxsize=256)
def _zoh_cached(a_bytes, b_bytes, n, nu, h):
    a = np.frombuffer(a_bytes).reshape(n, n)
    b = np.frombuffer(b_bytes).reshape(n, nu)
    aug = np.zeros((n + nu, n + nu))
    aug[:n, :n] = a
    aug[:n, n:] = b
    e = expm(aug * h)
    return e[:n, :n].copy(), e[:n, n:].copy()


def zoh(a, b, h):
    """
    Exact ZOH discretisation over ``h`` seconds: ``(Phi, Gamma)``.

    ``b`` may be a vector (one input) or a matrix (n, nu).
    """
    a = np.ascontiguousarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    vec = b.ndim == 1
    b2 = np.ascontiguousarray(b.reshape(a.shape[0], -1))
    phi, gam = _zoh_cached(a.tobytes(), b2.tobytes(), a.shape[0],
                           b2.shape[1], float(h))
    return phi, (gam[:, 0] if vec else gam)


def discretize(model, ts, delay=0.0):
    """
    Exact ZOH discretisation ``G_d``: ``(Phi, Gamma, C)`` over ``ts``.

    With an actuation ``delay`` D > 0 [s] (:class:`Actuation`) the state is
    extended by the commands still on their way, ``[x; u[k-q-1] ...
    u[k-1]]``, so that ``x[k+1] = Phi x[k] + (Gamma(Ts) - Gamma(Ts - d))
    u[k-q-1] + Gamma(Ts - d) u[k-q]`` (``D = q Ts + d``) is again one
    state-space model of input u[k]: the modified z-transform, exact.
    """
    a, b, c = model.state_space()
    phi, gam = zoh(a, b, number('ts', ts, positive=True))
    act = Actuation(ts, delay)
    if not act.delay_ns:
        return phi, gam, c
    n, m = phi.shape[0], act.whole + 1
    g_late = zoh(a, b, ts - act.phase)[1]
    g_early = gam - g_late
    big = np.zeros((n + m, n + m))
    big[:n, :n] = phi
    big[:n, n] = g_early                     # u[k-q-1]
    big[n:-1, n + 1:] = np.eye(m - 1)        # the line moves on
    g_big = np.zeros(n + m)
    g_big[-1] = 1.0                          # u[k] enters the line
    if m > 1:
        big[:n, n + 1] = g_late              # u[k-q]
    else:
        g_big[:n] = g_late                   # q = 0: u[k] itself
    return big, g_big, np.concatenate([c, np.zeros(m)])


def frequency_response_d(model, ts, w, delay=0.0):
    """``G_d(e^{j w Ts})`` of the ZOH-discretised model, ``w`` in rad/s."""
    phi, gam, c = discretize(model, ts, delay)
    w = np.atleast_1d(np.asarray(w, dtype=float))
    z = np.exp(1j * w * ts)
    eye = np.eye(phi.shape[0])
    out = np.array([c @ np.linalg.solve(zi * eye - phi, gam) for zi in z])
    return out.reshape(np.shape(w))


@dataclass(frozen=True)
class PlantOptions:
    """
    Real-stage effects, each off by default.

    Attributes
    ----------
    coulomb : float
        Coulomb friction force on the rigid mode [N], >= 0:
        ``-coulomb * sign(y_rb')``.  Being nonlinear it is evaluated at the
        start of each substep and held over it, so it is the one option
        whose result depends on the substep (first order in h).
    saturation : float
        Input limit |u| <= saturation [N], > 0 (inf: none).
    quantization : float
        Encoder resolution of the *measured* output [unit], >= 0 (0: none).
        The fine-grid output y(t) for evaluation is never quantised.
    noise_std : float
        Standard deviation of additive Gaussian measurement noise [unit].
    seed : int
        Seed of the measurement noise; the same seed gives the same output.
    delay : bool
        One-sample computational delay: the input for sample k is applied
        over [(k+1) Ts, (k+2) Ts); zero is applied over the first period.

    """

    coulomb: float = field(default=0.0, metadata=_doc(
        'Coulomb friction force on the rigid mode [N].', low=0.0, high=1e9))
    saturation: float = field(default=math.inf, metadata=_doc(
        'Input limit |u| <= saturation [N] (inf: none).', low=0.0,
        high=math.inf))
    quantization: float = field(default=0.0, metadata=_doc(
        'Encoder resolution of the measured output [unit] (0: none).',
        low=0.0, high=1e3))
    noise_std: float = field(default=0.0, metadata=_doc(
        'Measurement noise standard deviation [unit].', low=0.0, high=1e3))
    seed: int = field(default=0, metadata=_doc(
        'Noise seed (joint j uses seed + j).', low=0, high=2 ** 31 - 1))
    delay: bool = field(default=False, metadata=_doc(
        'One-sample computational delay (lockstep only).'))

    def __post_init__(self):
        """Validate the options."""
        number('coulomb', self.coulomb, nonnegative=True)
        if not (self.saturation > 0):
            raise ConfigurationError(
                'saturation must be > 0, got %r'
                % (self.saturation,))
        number('quantization', self.quantization, nonnegative=True)
        number('noise_std', self.noise_std, nonnegative=True)
        if isinstance(self.seed, bool) or int(self.seed) != self.seed:
            raise ConfigurationError(
                'seed must be an integer, got %r' %
                (self.seed,))


class Actuation:
    """
    When a command acts: u[k] on ``[k Ts + D, (k+1) Ts + D)``.

    A real drive applies its command at a fixed instant of its cycle
    (synchronous outputs, a distributed clock's shift, ros2_control's write
    in its update), so the input is a ZOH on a grid shifted by the constant
    actuation delay ``D``.  ``D = q Ts + d`` with ``q`` whole samples and
    the phase ``0 <= d < Ts``.

    Parameters
    ----------
    ts : float
        Control period [s].
    delay : float
        Actuation delay D [s], >= 0, a whole number of nanoseconds.
    whole_samples : int
        Whole periods added to ``delay`` (the plant's one-sample
        computational delay option).

    """

    def __init__(self, ts, delay=0.0, whole_samples=0):
        self.ts = number('ts', ts, positive=True)
        delay = number('actuation_delay', delay, nonnegative=True)
        ts_ns = round(self.ts * 1e9)
        d_ns = round(delay * 1e9)
        if abs(d_ns - delay * 1e9) > 1e-3:
            raise ConfigurationError(
                'actuation_delay must be a whole number of nanoseconds, got '
                '%r s' % (delay,))
        if d_ns > MAX_DELAY_PERIODS * ts_ns:
            raise ConfigurationError(
                'actuation_delay must be at most %d periods (%g s), got %r s'
                % (MAX_DELAY_PERIODS, MAX_DELAY_PERIODS * self.ts, delay))
        q, phase_ns = divmod(d_ns, ts_ns) if ts_ns else (0, 0)
        self.delay_ns = d_ns
        self.whole = int(q) + int(whole_samples)
        self.phase_ns = int(phase_ns)
        self.phase = phase_ns / 1e9

    @property
    def total(self):
        """Return the whole delay ``whole Ts + phase`` [s]."""
        return self.whole * self.ts + self.phase

    def split_maps(self, a, b, c, substeps):
        """
        Return the maps of one period whose input changes at the phase.

        Over ``[0, Ts)`` the input is ``u_before`` until ``d`` and
        ``u_after`` from it: ``x(t) = Phi(t) x0 + (Gamma(t) - Gamma(t -
        d)) u_before + Gamma(t - d) u_after`` for ``t > d`` (exact,
        by matrix exponential).
        """
        d, ts = self.phase, self.ts
        h = ts / substeps
        out_before = np.empty(substeps)
        out_after = np.zeros(substeps)
        for i in range(substeps):
            t = i * h
            g_t = zoh(a, b, t)[1]
            if t <= d:
                out_before[i] = c @ g_t
            else:
                g_rest = zoh(a, b, t - d)[1]
                out_before[i] = c @ (g_t - g_rest)
                out_after[i] = c @ g_rest
        g_ts = zoh(a, b, ts)[1]
        g_rest = zoh(a, b, ts - d)[1]
        return _SplitMaps(out_before, out_after, g_ts - g_rest, g_rest)


@dataclass
class _SplitMaps:
    out_before: np.ndarray   # (N,)  C (Gamma(i h) - Gamma(i h - d))
    out_after: np.ndarray    # (N,)  C Gamma(i h - d), 0 up to d
    gam_before: np.ndarray   # (n,)  Gamma(Ts) - Gamma(Ts - d)
    gam_after: np.ndarray    # (n,)  Gamma(Ts - d)


@dataclass
class _Maps:
    phi: np.ndarray          # (n, n)  over Ts
    gam: np.ndarray          # (n,)    over Ts
    out_x: np.ndarray        # (N, n)  C e^{A i h}
    out_u: np.ndarray        # (N,)    C Gamma(i h)
    phi_h: np.ndarray        # (n, n)  over h
    gam_h: np.ndarray        # (n, 2)  over h: [control, friction] inputs
    c: np.ndarray = field(repr=False, default=None)


class PlantSimulator:
    """
    Exact sampled-data simulation of one joint.

    Parameters
    ----------
    model : PlantModel
        The simulated (true) plant.  Model mismatch: give it a model that
        differs from the one the controller was designed with.
    ts : float
        Control period [s] (default 5 ms).
    substeps : int
        Fine-grid points per period, >= 1 (default 20: 250 us).
    options : PlantOptions
    x0 : array_like, shape (order,), optional
        Initial state (default: at rest at 0).
    actuation_delay : float
        D [s]: command u[k] acts on ``[k Ts + D, (k+1) Ts + D)``
        (:class:`Actuation`; ``options.delay`` adds one period).

    """

    def __init__(self, model=None, ts=5e-3, substeps=20, options=None,
                 x0=None, actuation_delay=0.0):
        self.model = model if model is not None else ModalModel()
        self.ts = number('ts', ts, positive=True)
        self.substeps = integer('substeps', substeps)
        self.h = self.ts / self.substeps
        self.options = options if options is not None else PlantOptions()
        a, b, c = self.model.state_space()
        self._a, self._b, self._c = a, b, c
        phi, gam = zoh(a, b, self.ts)
        out_x = np.empty((self.substeps, a.shape[0]))
        out_u = np.empty(self.substeps)
        for i in range(self.substeps):
            p_i, g_i = zoh(a, b, i * self.h)
            out_x[i] = c @ p_i
            out_u[i] = c @ g_i
        bf = self.model.friction_input()
        self._velocity = self.model.velocity_row()
        phi_h, gam_h = zoh(a, np.stack([b, bf], axis=1), self.h)
        self._maps = _Maps(phi, gam, out_x, out_u, phi_h, gam_h, c)
        self.actuation = Actuation(self.ts, actuation_delay,
                                   whole_samples=int(self.options.delay))
        self._split = (self.actuation.split_maps(a, b, c, self.substeps)
                       if self.actuation.phase else None)
        if self._split is not None and self.options.coulomb > 0:
            raise ConfigurationError(
                'options.coulomb needs an actuation delay of whole samples '
                '(Coulomb friction is evaluated per substep), got %r s'
                % (actuation_delay,))
        self._x0 = self._check_state(x0)
        self.reset()

    def _check_state(self, x0):
        n = self.model.order
        if x0 is None:
            return np.zeros(n)
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise ConfigurationError(
                'x0 must be %d finite values, got %r'
                % (n, x0.tolist()))
        return x0.copy()

    def reset(self, x0=None, seed=None):
        """Return to the initial state (or ``x0``), sample 0, fresh noise."""
        if x0 is not None:
            self._x0 = self._check_state(x0)
        self.x = self._x0.copy()
        self.k = 0
        self._held = np.zeros(self.actuation.whole + 1)
        self.rng = np.random.default_rng(
            self.options.seed if seed is None else seed)
        self.saturated = 0

    @property
    def t(self):
        """Return the current time ``k Ts`` [s]."""
        return self.k * self.ts

    @property
    def y(self):
        """Return the true continuous-time output now [unit]."""
        return float(self._c @ self.x)

    def measure(self, y=None):
        """
        Measured output: quantised, plus seeded noise if enabled.

        ``y`` is the true output to measure (default: the output now).
        """
        y = self.y if y is None else float(y)
        opt = self.options
        if opt.noise_std > 0:
            y += opt.noise_std * self.rng.standard_normal()
        if opt.quantization > 0:
            y = opt.quantization * math.floor(y / opt.quantization + 0.5)
        return y

    def applied_input(self, u):
        """Return the input the plant really sees for command ``u``."""
        u = float(u)
        lim = self.options.saturation
        if abs(u) > lim:
            self.saturated += 1
            u = math.copysign(lim, u)
        return u

    def step(self, u, out=None):
        """
        Take command ``u`` for sample k, simulate ``[k Ts, (k+1) Ts)``.

        Command u[k] acts on ``[k Ts + D, (k+1) Ts + D)`` (D: the
        :attr:`actuation` delay, 0 by default); before its instant the
        previous command is held.

        Parameters
        ----------
        u : float
            Control command [N] for sample k.
        out : ndarray, shape (substeps,), optional
            Where to write the fine-grid output.

        Returns
        -------
        y_fine : ndarray, shape (substeps,)
            True output at ``k Ts + i h``, i = 0 ... substeps-1.

        """
        if not math.isfinite(u):
            raise ConfigurationError('u must be finite, got %r' % (u,))
        u = self.applied_input(u)
        # held: u[k-q-1] ... u[k-1]; u[k-q-1] acts until the phase,
        # u[k-q] from it on (the whole period when the phase is 0).
        held = self._held
        u_before = held[0]
        held[:-1] = held[1:]
        held[-1] = u
        u = held[0]
        mp = self._maps
        if out is None:
            out = np.empty(self.substeps)
        if self._split is not None:
            sp = self._split
            np.dot(mp.out_x, self.x, out=out)
            out += sp.out_before * u_before
            out += sp.out_after * u
            self.x = mp.phi @ self.x + sp.gam_before * u_before \
                + sp.gam_after * u
        elif self.options.coulomb > 0:
            fc = self.options.coulomb
            x = self.x
            for i in range(self.substeps):
                out[i] = mp.c @ x
                f = -fc * np.sign(self._velocity @ x)
                x = mp.phi_h @ x + mp.gam_h[:, 0] * u + mp.gam_h[:, 1] * f
            self.x = x
        else:
            np.dot(mp.out_x, self.x, out=out)
            out += mp.out_u * u
            self.x = mp.phi @ self.x + mp.gam * u
        self.k += 1
        return out

    def propagate(self, dt, u):
        """
        Advance the state by an arbitrary ``dt`` [s] with input ``u`` held.

        For the real-time mode, where inputs change at arbitrary instants.
        Does not change ``k``.
        """
        if dt <= 0:
            return
        phi, gam = zoh(self._a, self._b, float(dt))
        self.x = phi @ self.x + gam * self.applied_input(u)

    def output_after(self, dt, u):
        """Return the true output ``dt`` s ahead with ``u`` held (no step)."""
        phi, gam = zoh(self._a, self._b, float(dt))
        return float(self._c @ (phi @ self.x + gam * self.applied_input(u)))


class JointPlants:
    """J independent joints, each its own :class:`PlantSimulator`."""

    def __init__(self, simulators):
        self.sims = list(simulators)
        if not self.sims:
            raise ConfigurationError('at least one joint is required')
        ts = {s.ts for s in self.sims}
        sub = {s.substeps for s in self.sims}
        if len(ts) != 1 or len(sub) != 1:
            raise ConfigurationError('all joints must share ts and substeps')
        self.ts = ts.pop()
        self.substeps = sub.pop()
        self.fine = np.zeros((len(self.sims), self.substeps))

    @property
    def n_joints(self):
        """Return the number of joints J."""
        return len(self.sims)

    @property
    def k(self):
        """Return the current sample index."""
        return self.sims[0].k

    def reset(self, seed=None):
        """Reset every joint."""
        for s in self.sims:
            s.reset(seed=seed)

    def measure(self):
        """Measured outputs, shape (J,)."""
        return np.array([s.measure() for s in self.sims])

    def outputs(self):
        """Return the true outputs now, shape (J,)."""
        return np.array([s.y for s in self.sims])

    def step(self, u):
        """Step every joint with its command; fine outputs, shape (J, N)."""
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.size != len(self.sims):
            raise ConfigurationError(
                'u must have %d entries, got %d'
                % (len(self.sims), u.size))
        for i, s in enumerate(self.sims):
            s.step(u[i], out=self.fine[i])
        return self.fine


def joint_plants(base, n_joints, ts, substeps, options=None, mass_scale=(),
                 frequency_scale=(), initial_position=(), actuation_delay=0.0):
    """
    Build the simulators of J joints from one base model.

    The plant node and the offline loop both build their plants here.
    Joint j simulates ``base.scaled(mass_scale[j], frequency_scale[j])`` at
    rest at ``initial_position[j]``, with the noise seed ``seed + j``.

    Parameters
    ----------
    base : PlantModel
        The model before the per-joint scales.
    n_joints : int
        Number of joints J.
    ts : float
        Control period [s].
    substeps : int
        Fine-grid points per period.
    options : PlantOptions, optional
        Shared options (the seed is offset per joint).
    mass_scale, frequency_scale, initial_position : sequence of float
        Per joint; empty means 1, 1 and 0.
    actuation_delay : float
        D [s]: u[k] acts on ``[k Ts + D, (k+1) Ts + D)`` (:class:`Actuation`).

    Returns
    -------
    JointPlants

    """
    n_joints = integer('n_joints', n_joints)
    opts = options if options is not None else PlantOptions()
    sims = []
    for j, (ms, fs, p0) in enumerate(zip(
            per_joint('mass_scale', mass_scale, n_joints, 1.0),
            per_joint('frequency_scale', frequency_scale, n_joints, 1.0),
            per_joint('initial_position', initial_position, n_joints,
                      0.0))):
        model = base.scaled(mass=ms, frequency=fs)
        x0 = model.rest_state(p0)
        joint_opts = PlantOptions(**{**opts.__dict__, 'seed': opts.seed + j})
        sims.append(PlantSimulator(model, ts, substeps, joint_opts, x0,
                                   actuation_delay))
    return JointPlants(sims)
