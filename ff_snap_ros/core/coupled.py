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
A coupled multi-axis stage: rigid axes that share flexible modes.

Model.  J axes, each a rigid body of mass m driven by its own motor
(``1/(m s^2)``), and flexible modes that every motor drives and every
encoder sees, each through the mode's shape ``c`` (one participation per
axis, e.g. a gantry whose bridge twists under both motors).  Mode r has
the modal displacement ``q_r`` [unit of the axes] at a point where its
shape is 1, modal mass ``mu_r`` [kg], damping ratio ``zeta_r`` and
frequency ``w_r``:

``mu_r (q_r'' + 2 zeta_r w_r q_r' + w_r^2 q_r) = k_r c_r' u``,
``y = y_rb + sum_r c_r q_r``,

so that

``G(s) = I / (m s^2) + sum_r k_r c_r c_r' / (mu_r (s^2 + 2 zeta_r w_r s
+ w_r^2))``,

symmetric (the motor that drives a mode sees it with the same shape).  The
mode gain ``k_r = -1`` is the paper's kind: the encoder reads the load
beyond the compliance, so that on one axis with ``c = 1`` and ``mu = m``
the model is the paper's two-inertia stage (eq. 3) exactly.  The state is
``[y_rb1, y_rb1', ..., y_rbJ, y_rbJ', q_1, q_1', ...]``.

The inverse.  With one mode (Sherman-Morrison on ``I + s^2 m H(s)``)

``G^-1(s) = m s^2 I + D c c' s^4 / q~(s)``,
``q~(s) = 1 + (2 zeta / w) s + (1 + k m |c|^2 / mu) s^2 / w^2``,

with ``D = -k m^2 / (mu w^2)`` the snap coefficient of eq. (8); ``q~`` is
the zero polynomial: the transmission zeros of G are its roots.  On the
paper's axis (``|c| = 1``, ``mu = m``, ``k = -1``) the ``s^2`` term
vanishes and the one zero is the fast ``-w / (2 zeta)`` (-16965 rad/s);
with a second axis that sees the mode (``|c|^2 = 1.49``) the ``s^2``
term turns negative and the zeros are a pair ``+-`` about ``w / 0.7``: 78
Hz, one in the right half plane.  The low-frequency extension ``m s^2 I +
D c c' s^4`` takes ``q~ = 1``.

Simulation.  :class:`CoupledPlants` holds the J inputs over each period
(ZOH) and propagates the coupled state by the matrix exponential of
``[[A, B], [0, 0]]`` (exact, as :class:`.plant.PlantSimulator`), with the
interface of :class:`.plant.JointPlants`, so that the offline loop runs it
unchanged.
"""

from dataclasses import dataclass, field
import numpy as np

from . import paper
from .checks import integer, number
from .errors import ConfigurationError
from .plant import Actuation, zoh

__all__ = ['CoupledPlants', 'CoupledStage']


def _floats(name, values):
    vals = np.atleast_1d(np.asarray(values, dtype=float))
    if vals.ndim != 1 or not np.all(np.isfinite(vals)):
        raise ConfigurationError('%s must be a flat finite sequence' % name)
    return tuple(float(v) for v in vals)


@dataclass(frozen=True)
class CoupledStage:
    """
    J rigid axes that share flexible modes (see the module).

    Parameters
    ----------
    m : float
        Mass of each axis [kg], > 0.
    k : tuple of float
        Mode gains (-1: the encoders read the load, as the paper's stage).
    zeta : tuple of float
        Mode damping ratios, >= 0.
    omega : tuple of float
        Mode frequencies [rad/s], > 0.
    shape : tuple of tuple of float
        Mode shapes: ``shape[r][i]`` is mode r's participation at axis i
        (what motor i drives of it and encoder i sees).
    modal_mass : tuple of float
        Modal masses mu_r [kg], > 0 (empty: m for every mode).

    """

    m: float = paper.MODAL['m']
    k: tuple = paper.MODAL['k']
    zeta: tuple = paper.MODAL['zeta']
    omega: tuple = paper.MODAL['omega']
    shape: tuple = ((1.0, 0.7),)
    modal_mass: tuple = ()

    def __post_init__(self):
        """Validate and normalise the parameters."""
        put = _setter(self)
        put('m', number('m', self.m, positive=True))
        for name in ('k', 'zeta', 'omega'):
            put(name, _floats(name, getattr(self, name)))
        shape = np.atleast_2d(np.asarray(self.shape, dtype=float))
        modes = len(self.k)
        mu = self.modal_mass or (self.m,) * modes
        put('modal_mass', _floats('modal_mass', mu))
        if not (len(self.zeta) == len(self.omega) == len(self.modal_mass)
                == shape.shape[0] == modes) or shape.shape[1] < 1:
            raise ConfigurationError(
                'k, zeta, omega, modal_mass and shape need one entry per '
                'mode (shape: one row of axes per mode)')
        if not np.all(np.isfinite(shape)):
            raise ConfigurationError('shape must be finite')
        if (min(self.zeta) < 0 or min(self.omega) <= 0
                or min(self.modal_mass) <= 0):
            raise ConfigurationError(
                'zeta must be >= 0, omega and modal_mass > 0')
        put('shape', tuple(tuple(float(v) for v in row) for row in shape))

    @property
    def n_axes(self):
        """Return the number of axes J."""
        return len(self.shape[0])

    @property
    def modes(self):
        """Return the number of flexible modes."""
        return len(self.k)

    @property
    def order(self):
        """Return the state dimension ``2 J + 2 modes``."""
        return 2 * self.n_axes + 2 * self.modes

    @property
    def mass(self):
        """Return the mass of each axis [kg] (the controller's nominal)."""
        return self.m

    def state_space(self):
        """Continuous-time ``(A, B, C)``, shapes (n, n), (n, J), (J, n)."""
        jj, n = self.n_axes, self.order
        a, b, c = np.zeros((n, n)), np.zeros((n, jj)), np.zeros((jj, n))
        for i in range(jj):
            a[2 * i, 2 * i + 1] = 1.0
            b[2 * i + 1, i] = 1.0 / self.m
            c[i, 2 * i] = 1.0
        for r, (k, z, w, mu) in enumerate(zip(self.k, self.zeta, self.omega,
                                              self.modal_mass)):
            row = 2 * jj + 2 * r
            a[row, row + 1] = 1.0
            a[row + 1, row] = -w * w
            a[row + 1, row + 1] = -2.0 * z * w
            b[row + 1] = k * np.asarray(self.shape[r]) / mu
            c[:, row] = self.shape[r]
        return a, b, c

    def frequency_response(self, w):
        """``G(j w)`` in closed form, shape ``w.shape + (J, J)``."""
        s = 1j * np.asarray(w, dtype=float)[..., None, None]
        g = np.eye(self.n_axes) / (self.m * s * s)
        for k, z, om, mu, c in zip(self.k, self.zeta, self.omega,
                                   self.modal_mass, self.shape):
            cc = np.outer(c, c)
            g = g + k * cc / (mu * (s * s + 2 * z * om * s + om * om))
        return g

    def snap_matrix(self):
        """``D = -m^2 sum_r k_r c_r c_r' / (mu_r w_r^2)`` [kg s^2], (J, J)."""
        d = np.zeros((self.n_axes, self.n_axes))
        for k, om, mu, c in zip(self.k, self.omega, self.modal_mass,
                                self.shape):
            d -= self.m ** 2 * k * np.outer(c, c) / (mu * om * om)
        return d

    def zero_polynomial(self):
        """
        Return ``q~(s)`` of the one mode, ascending: ``[1, a1, a2]``.

        ``G^-1 = m s^2 I + D s^4 / q~(s)`` (see the module); its roots are
        the transmission zeros of G.
        """
        if self.modes != 1:
            raise ConfigurationError('the zero polynomial is for one mode')
        k, z, w, mu = self.k[0], self.zeta[0], self.omega[0], \
            self.modal_mass[0]
        c2 = float(np.dot(self.shape[0], self.shape[0]))
        return np.array([1.0, 2 * z / w, (1 + k * self.m * c2 / mu) / w ** 2])

    def transmission_zeros(self):
        """Return the zeros of G (the roots of ``q~``), one mode."""
        a = self.zero_polynomial()
        if a[2] == 0:
            return np.array([-1.0 / a[1]])
        return np.roots(a[::-1])

    def sampled_zeros(self, ts):
        """
        Return the transmission zeros of the ZOH model ``G_d(z)``.

        The finite generalised eigenvalues of the Rosenbrock pencil
        ``[[Phi - z I, Gamma], [C, 0]]``, sorted by modulus (the sampled
        images of the zeros of G, and the sampling zeros).
        """
        from scipy.linalg import eigvals
        a, b, c = self.state_space()
        phi, gam = zoh(a, b, number('ts', ts, positive=True))
        n, jj = b.shape
        big = np.block([[phi, gam], [c, np.zeros((jj, jj))]])
        eye = np.zeros_like(big)
        eye[:n, :n] = np.eye(n)
        z = eigvals(big, eye)
        z = z[np.isfinite(z)]
        z = np.real_if_close(z, tol=1e6)
        return z[np.argsort(np.abs(z))]

    def rest_state(self, positions):
        """Return the state at rest at ``positions`` (J,): the rigid bodies."""
        p = np.asarray(positions, dtype=float).reshape(-1)
        if p.size != self.n_axes:
            raise ConfigurationError('positions must have %d entries'
                                     % self.n_axes)
        x0 = np.zeros(self.order)
        x0[0:2 * self.n_axes:2] = p
        return x0


def _setter(obj):
    """Return a setter of a frozen dataclass's fields (in __post_init__)."""
    return lambda name, value: object.__setattr__(obj, name, value)


@dataclass
class _Maps:
    phi: np.ndarray          # (n, n)     over Ts
    gam: np.ndarray          # (n, J)     over Ts
    out_x: np.ndarray        # (J, N, n)  C e^{A i h}
    out_u: np.ndarray        # (J, N, J)  C Gamma(i h)
    c: np.ndarray = field(repr=False, default=None)


class CoupledPlants:
    """
    Exact sampled-data simulation of a :class:`CoupledStage`.

    The interface of :class:`.plant.JointPlants` (``step(u) -> (J, N)``,
    ``measure``, ``outputs``, ``reset``), so that :func:`.loop.run` runs
    it.  The measurement is the true output ``y(k Ts)``.

    Parameters
    ----------
    model : CoupledStage
    ts : float
        Control period [s].
    substeps : int
        Fine-grid points per period.
    start : sequence of float
        Rest positions of the axes (empty: 0).
    actuation_delay : float
        D [s], whole periods only: u[k] acts on ``[k Ts + D, (k+1) Ts +
        D)``.

    """

    def __init__(self, model, ts=paper.TS, substeps=paper.SUBSTEPS, start=(),
                 actuation_delay=0.0):
        self.model = model
        self.ts = number('ts', ts, positive=True)
        self.substeps = integer('substeps', substeps)
        self.actuation = Actuation(self.ts, actuation_delay)
        if self.actuation.phase:
            raise ConfigurationError(
                'the coupled stage takes an actuation delay of whole '
                'periods, got %r s' % (actuation_delay,))
        a, b, c = model.state_space()
        jj, n, nn = model.n_axes, model.order, self.substeps
        h = self.ts / nn
        out_x, out_u = np.empty((jj, nn, n)), np.empty((jj, nn, jj))
        for i in range(nn):
            p_i, g_i = zoh(a, b, i * h)
            out_x[:, i] = c @ p_i
            out_u[:, i] = c @ g_i
        phi, gam = zoh(a, b, self.ts)
        self._maps = _Maps(phi, gam, out_x, out_u, c)
        self._x0 = model.rest_state(list(start) or [0.0] * jj)
        self.fine = np.zeros((jj, nn))
        self.reset()

    @property
    def n_joints(self):
        """Return the number of axes J."""
        return self.model.n_axes

    def reset(self, seed=None):
        """Return to rest at the start positions, sample 0."""
        self.x = self._x0.copy()
        self.k = 0
        self._held = np.zeros((self.actuation.whole + 1, self.n_joints))

    def outputs(self):
        """Return the true outputs now, shape (J,)."""
        return self._maps.c @ self.x

    def measure(self):
        """Measured outputs, shape (J,): the true ``y(k Ts)``."""
        return self.outputs()

    def step(self, u):
        """Hold the commands u (J,) over the period; fine outputs (J, N)."""
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.size != self.n_joints or not np.all(np.isfinite(u)):
            raise ConfigurationError('u must be %d finite values'
                                     % self.n_joints)
        held = self._held
        held[:-1] = held[1:]
        held[-1] = u
        u = held[0]
        mp = self._maps
        np.einsum('jin,n->ji', mp.out_x, self.x, out=self.fine)
        self.fine += np.einsum('jik,k->ji', mp.out_u, u)
        self.x = mp.phi @ self.x + mp.gam @ u
        self.k += 1
        return self.fine
