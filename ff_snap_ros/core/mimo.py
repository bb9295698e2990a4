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
Multi-input feedforward for a coupled stage: theta as a matrix.

Bases.  A basis set is P signals ``Psi (P, K)`` made from the references
of all J axes: row ``j B + b`` is basis b of axis j's reference
(:func:`reference_bases`: the package's ``xi_mr`` / ``xi_bd`` bases, or
:func:`modal_bases`: acceleration and the rational filtered acceleration
of :mod:`.rational`).  Input i's feedforward is ``u_ff_i = sum_p
Theta[i, p] Psi_p``: a diagonal Theta is the package's per-joint
feedforward, a full one lets every input use every axis's reference.

Learning.  The loop (:func:`.loop.run` with :class:`.coupled.CoupledPlants`,
K on every axis) is linear, so its error is ``e = e_0 - T u_ff`` with
``T`` the lifted map from the J feedforward sequences to the J fine-grid
errors, built from one impulse response per input (:class:`LiftedLoop`).
The gradient of theta is ``T`` applied to the bases; least squares, the
norm-optimal ILC of :class:`.ilc.Learner` and the free-u_ff lower bound
all use it.

MIMO PTC (:func:`ptc_inputs`): the multirate inversion of the coupled
model, lifted over the frame of its largest controllability index (4
samples for the stage); its desired state comes from the zero dynamics,
which for the stage are the mode driven by the filtered acceleration
(``q = k m c' w / (mu w_r^2)``), integrated stably (non-causally) by
:func:`.rational.filtered_acceleration`.
"""

from dataclasses import dataclass

import numpy as np

from . import loop
from .coupled import CoupledPlants, CoupledStage
from .differentiators import differentiator, lift
from .errors import ConfigurationError
from .experiment import Setup
from .feedforward import basis
from .plant import zoh
from .rational import filtered_acceleration

__all__ = ['CoupledSetup', 'LiftedLoop', 'MatrixFeedforwardStream',
           'continuous_denominator',
           'coupled_setup', 'fit_denominator', 'ilc_trials', 'least_squares',
           'modal_bases', 'physical_theta', 'ptc_frame', 'ptc_inputs',
           'reference_bases', 'roots_of', 'sampled_denominator',
           'sampled_rational_psi', 'structure_mask', 'trial_gradient']

#: Reference samples past the run that the bases read (one mr frame of 4).
_TAIL = 8


@dataclass(frozen=True)
class CoupledSetup(Setup):
    """A :class:`.experiment.Setup` whose plant is a :class:`CoupledStage`."""

    def make_plants(self):
        """Fresh coupled simulator, at rest at the start positions."""
        return CoupledPlants(self.plant, self.ts, self.substeps, self.start,
                             self.actuation_delay)


def coupled_setup(stage=None, scale=(1.0, 0.0), **kwargs):
    """
    Return the paper's experiment on a coupled stage.

    Axis j moves the paper's move times ``scale[j]`` (default: axis 1
    moves, axis 2 holds); the paper's K runs on every axis.
    """
    stage = stage if stage is not None else CoupledStage()
    names = tuple('axis%d' % (i + 1) for i in range(stage.n_axes))
    return CoupledSetup(joints=names, plant=stage, scale=tuple(scale),
                        **kwargs)


def _states(setup, shift=0.0):
    """Return the reference states the feedforward reads, (J, K + 8, 5)."""
    return loop.reference_samples(setup.reference, setup.ts,
                                  setup.samples + _TAIL,
                                  shift + setup.compensation)


def reference_bases(setup, orders, name):
    """Return the package's bases of every axis's reference, (J B, K)."""
    psi = basis(_states(setup), setup.ts, orders, name)   # (J, K+, B)
    kk = setup.samples
    return np.transpose(psi[:, :kk], (0, 2, 1)).reshape(-1, kk)


def modal_bases(setup, a1, a2, velocity=True):
    """
    Return the acceleration and filtered-acceleration bases, (J B, K).

    Per axis: (the sampled velocity r'), ``xi_mr^2 r`` and ``xi_mr^2 w``
    with ``w = r'' / (1 + a1 s + a2 s^2)`` (:mod:`.rational`); ``a1 = a2
    = 0`` takes ``w = r''``.
    """
    ts, kk = setup.ts, setup.samples
    x = _states(setup)
    t = (np.arange(kk + _TAIL) * ts + setup.compensation)
    if a1 == 0 and a2 == 0:
        xw = x[..., 2:4]
    else:
        xw = filtered_acceleration(setup.reference, t, a1, a2)
    mr = differentiator('mr')
    cols = [mr.batch(x, 2, ts), mr.batch(xw, 2, ts)]
    if velocity:
        cols.insert(0, x[..., 1])
    psi = np.stack([c[:, :kk] for c in cols], axis=1)     # (J, B, K)
    return psi.reshape(-1, kk)


def physical_theta(stage, layout):
    """
    Return the physical Theta (J, J B) of the stage for a basis layout.

    ``layout`` maps a basis position to what it multiplies: 'mass'
    (``m I``), 'snap' (the snap matrix D), 'viscous' (0).
    """
    jj = stage.n_axes
    nb = len(layout)
    theta = np.zeros((jj, jj * nb))
    blocks = dict(mass=stage.m * np.eye(jj), snap=stage.snap_matrix(),
                  viscous=np.zeros((jj, jj)))
    for b, what in enumerate(layout):
        theta[:, b::nb] = blocks[what]
    return theta


def structure_mask(n_axes, n_basis, structure):
    """
    Return which Theta entries are free, (J, J B) of bool.

    'diagonal': input i uses axis i's bases; 'full': every axis's.
    """
    if structure == 'full':
        return np.ones((n_axes, n_axes * n_basis), dtype=bool)
    if structure == 'diagonal':
        return np.kron(np.eye(n_axes, dtype=bool),
                       np.ones((1, n_basis), dtype=bool))
    raise ConfigurationError("structure must be 'diagonal' or 'full', got %r"
                             % (structure,))


class LiftedLoop:
    """
    The closed loop's lifted map ``e = e_0 - T u_ff`` (fine grid).

    Parameters
    ----------
    setup : CoupledSetup or Setup
        The loop; its plants are simulated once per input.

    """

    def __init__(self, setup):
        self.setup = setup
        jj, kk, nn = setup.n_joints, setup.samples, setup.substeps
        self.e0 = loop.run(setup).e_fine                     # (J, M)
        m = self.e0.shape[1]
        self.t = np.zeros((jj * m, jj * kk))
        for i in range(jj):
            imp = np.zeros((jj, kk))
            imp[i, 0] = 1.0
            h = -loop.run(setup, loop.ArrayFeedforward(imp),
                          injection=True).e_fine           # (J, M)
            for k in range(kk):
                for j in range(jj):
                    self.t[j * m + k * nn:(j + 1) * m, i * kk + k] = \
                        h[j, :m - k * nn]

    def error(self, u_ff):
        """Return ``e_0 - T u_ff`` (J, M) for u_ff (J, K)."""
        e = self.e0.reshape(-1) - self.t @ np.asarray(u_ff).reshape(-1)
        return e.reshape(self.e0.shape)

    def gradient(self, psi, mask):
        """Return G (J M, free entries): the error per unit Theta entry."""
        kk = self.setup.samples
        cols = []
        for i, p in zip(*np.nonzero(mask)):
            cols.append(self.t[:, i * kk:(i + 1) * kk] @ psi[p])
        return np.stack(cols, axis=1)

    def least_squares(self, psi, mask):
        """Return the Theta (J, P) of least ``||e||`` on the fine grid."""
        return least_squares([(self, psi)], mask)

    def lower_bound(self):
        """Return the free per-sample u_ff (J, K) and its error (J, M)."""
        u, *_ = np.linalg.lstsq(self.t, self.e0.reshape(-1), rcond=None)
        u = u.reshape(self.setup.n_joints, -1)
        return u, self.error(u)


def least_squares(trials, mask):
    """
    Return the Theta (J, P) of least summed ``||e||^2`` over several moves.

    ``trials`` is a list of ``(LiftedLoop, Psi)``: one Theta for all (a
    move where the axes' references are proportional, as the diagonal
    one, cannot tell the axes' columns apart; two moves of one axis each
    can).  Entries whose basis is zero on every move stay 0; the minimum
    norm solution where the moves leave Theta undetermined.
    """
    mask = mask & np.any([np.any(psi != 0, axis=1) for _, psi in trials],
                         axis=0)[None, :]
    g = np.concatenate([lifted.gradient(psi, mask)
                        for lifted, psi in trials])
    e0 = np.concatenate([lifted.e0.reshape(-1) for lifted, _ in trials])
    scale = np.linalg.norm(g, axis=0)
    th, *_ = np.linalg.lstsq(g / scale, e0, rcond=None)
    theta = np.zeros(mask.shape)
    theta[mask] = th / scale
    return theta


def ptc_frame(stage, ts):
    """
    Return the shortest frame whose lifted input matrix has full rank.

    ``n / J`` samples are not enough when the controllability indices
    differ (the stage's: a combination of the inputs with ``c' u = 0``
    drives only the rigid bodies), so the frame is the largest index and
    the inputs left free are chosen of least norm (the pseudo-inverse).

    Returns
    -------
    frame : int
    a_l, b_l : ndarray
        ``Phi^frame`` and ``[Phi^(frame-1) Gamma, ..., Gamma]``.

    """
    a, b, c = stage.state_space()
    phi, gam = zoh(a, b, ts)
    jj, n = b.shape[1], a.shape[0]
    for frame in range(-(-n // jj), n + 1):
        a_l, b_l, _, _ = lift(phi, gam, c, np.zeros((jj, jj)), frame)
        sv = np.linalg.svd(b_l, compute_uv=False)
        if sv[n - 1] > 1e-9 * sv[0]:
            return frame, a_l, b_l
    raise ConfigurationError('the stage is not controllable')


def ptc_inputs(setup):
    """
    MIMO PTC of the setup's coupled stage: u_ff (J, K).

    Frames of :func:`ptc_frame` samples: ``u = B_l^+ (x_d[i+1] -
    Phi^frame x_d[i])``, with ``x_d = [r - c q, r' - c q', q, q']``
    (one mode) and q the zero dynamics' stable solution.
    """
    stage = setup.plant
    jj, n = stage.n_axes, stage.order
    if stage.modes != 1:
        raise ConfigurationError('MIMO PTC here takes one mode')
    frame, a_l, b_l = ptc_frame(stage, setup.ts)
    kk = setup.samples
    frames = -(-kk // frame)
    t = np.arange(frames + 1) * frame * setup.ts + setup.compensation
    x = setup.reference.evaluate(t)                          # (J, F+1, 5)
    _, a1, a2 = stage.zero_polynomial()
    w = filtered_acceleration(setup.reference, t, a1, a2)     # (J, F+1, 2)
    gain = stage.k[0] * stage.m / (stage.modal_mass[0] * stage.omega[0] ** 2)
    shape = np.asarray(stage.shape[0])
    q = gain * np.einsum('j,jfd->fd', shape, w)               # (F+1, 2)
    xd = np.zeros((frames + 1, n))
    for j in range(jj):
        xd[:, 2 * j:2 * j + 2] = x[j, :, :2] - shape[j] * q
    xd[:, 2 * jj:] = q
    u = (xd[1:] - xd[:-1] @ a_l.T) @ np.linalg.pinv(b_l).T   # (F, frame J)
    return u.reshape(-1, jj).T[:, :kk]


def ilc_trials(setup, psi, mask, gradient, trials=8, w_delta=0.0,
               w_theta=0.0, theta0=None):
    """
    Norm-optimal ILC of a matrix Theta, trial by trial on the setup's loop.

    Each trial runs the loop (:func:`.loop.run`) with ``u_ff = Theta Psi``
    and updates the free entries by :class:`.ilc.Learner` (``We = 1``,
    ``Wt = 0``, relative ``Wd = w_delta``).

    Parameters
    ----------
    setup : CoupledSetup
        The loop the trials run on.
    psi : ndarray, shape (P, K)
        The bases (:func:`reference_bases`, :func:`modal_bases`, ...).
    mask : ndarray of bool, shape (J, P)
        The free entries (:func:`structure_mask`); entries whose basis is
        zero on this reference are left out.
    gradient : callable
        ``f(psi, mask) -> G``: :meth:`LiftedLoop.gradient` of the nominal
        loop (model-based) or of the trials' loop (data-driven).
    trials : int
        Trials run (the first with ``theta0``).
    w_delta : float
        Relative weight of ``||theta - theta_j||^2`` (0: one step).
    w_theta : float
        Relative weight of ``||theta||^2``: > 0 where the move leaves
        Theta undetermined (proportional references), else the iteration
        has a direction that does not converge.
    theta0 : ndarray, shape (J, P), optional
        The first trial's Theta (default 0).

    Returns
    -------
    thetas : list of ndarray (J, P)
        Theta of every trial, the first one included.
    errors : list of ndarray (J, M)
        The fine-grid error of every trial.

    """
    from .ilc import Learner
    mask = mask & np.any(psi != 0, axis=1)[None, :]
    learner = Learner(gradient(psi, mask), w_theta=w_theta,
                      w_delta=w_delta)
    theta = np.zeros(mask.shape) if theta0 is None else theta0.copy()
    thetas, errors = [], []
    for _ in range(trials):
        e = loop.run(setup, loop.ArrayFeedforward(theta @ psi)).e_fine
        thetas.append(theta.copy())
        errors.append(e)
        theta = theta.copy()
        theta[mask] = learner.update(theta[mask], e.reshape(-1))
    return thetas, errors


def trial_gradient(setup):
    """
    Return the data-driven gradient: one injection trial per Theta entry.

    ``f(psi, mask) -> G``: for each free entry (i, p) the loop runs with
    ``Psi_p`` fed forward on input i alone and the feedback's reference at
    rest (:func:`.loop.run` with ``injection=True``); the column is minus
    its error, as :meth:`LiftedLoop.gradient` computes from the model.
    """
    def gradient(psi, mask):
        cols = []
        for i, p in zip(*np.nonzero(mask)):
            u = np.zeros((setup.n_joints, setup.samples))
            u[i] = psi[p]
            cols.append(-loop.run(setup, loop.ArrayFeedforward(u),
                                  injection=True).e_fine.reshape(-1))
        return np.stack(cols, axis=1)
    return gradient


def sampled_rational_psi(setup, orders, roots):
    """Return the sampled-data rational bases of every axis, (J B, K)."""
    from .rational import sampled_rational_bases
    r = _states(setup)[..., 0]                               # (J, K+)
    psi = sampled_rational_bases(r, setup.ts, orders, roots)  # (B, J, K+)
    kk = setup.samples
    return np.transpose(psi[..., :kk], (1, 0, 2)).reshape(-1, kk)


def fit_denominator(lifted, bases, x0, n_basis, structure='full',
                    iterations=400):
    """
    Learn the denominator of rational bases (variable projection).

    For a denominator ``x`` (Nelder-Mead) Theta is the least-squares
    optimum, and the cost is the fine-grid ``||e||^2`` that remains, all
    from the lifted loop (measured by impulse trials, or the model's).

    Parameters
    ----------
    lifted : LiftedLoop
        The loop whose fine-grid error is minimised.
    bases : callable
        ``f(x) -> Psi (J B, K)``, or None where x is not admissible
        (:func:`sampled_denominator`, :func:`continuous_denominator`).
    x0 : array_like
        The first denominator.
    n_basis : int
        Bases per axis B.
    structure : str
        Theta's structure (:func:`structure_mask`).
    iterations : int
        Most Nelder-Mead iterations.

    Returns
    -------
    x : ndarray
        The learned denominator.
    theta : ndarray, shape (J, J B)

    """
    from scipy.optimize import minimize
    mask = structure_mask(lifted.setup.n_joints, n_basis, structure)

    def solve(x):
        psi = bases(x)
        if psi is None:
            return None, np.inf
        theta = lifted.least_squares(psi, mask)
        return theta, float(np.sum(lifted.error(theta @ psi) ** 2))

    res = minimize(lambda x: solve(x)[1], np.asarray(x0, dtype=float),
                   method='Nelder-Mead',
                   options=dict(maxiter=iterations, xatol=1e-10,
                                fatol=1e-30))
    return res.x, solve(res.x)[0]


def sampled_denominator(setup, orders):
    """
    Return ``x -> Psi`` of the sampled-data rational bases.

    x holds the monic coefficients of ``N~(z)`` after the leading 1
    (:func:`roots_of`); a root within 1e-6 of the unit circle is refused.
    """
    def bases(coef):
        roots = roots_of(coef)
        if np.any(np.abs(np.abs(roots) - 1.0) < 1e-6):
            return None
        return sampled_rational_psi(setup, orders, roots)
    return bases


def roots_of(coef):
    """Return the roots of the monic ``z^n + coef[0] z^(n-1) + ...``."""
    return np.roots(np.concatenate([[1.0], coef]))


def continuous_denominator(setup, scale, velocity=True):
    """
    Return ``x -> Psi`` of :func:`modal_bases` with ``q~ = 1 + a1 s + a2 s^2``.

    ``x = (a1 / scale, a2 / scale^2)``: a time scale [s] (e.g. ``1 / w``)
    keeps the two coordinates of one size for the search.
    """
    def bases(x):
        if x[0] == 0 and x[1] == 0:
            return None
        return modal_bases(setup, x[0] * scale, x[1] * scale ** 2, velocity)
    return bases


class MatrixFeedforwardStream:
    """
    Streaming ``u_ff = Theta Psi`` with a matrix Theta (J, J B).

    The streaming form of :func:`reference_bases` times Theta, with the
    interface of :class:`.feedforward.FeedforwardStream` (``push(x) ->
    (first, u_ff)``, ``preview``, ``set_theta`` at the next super-frame
    boundary), for a node to run: the basis functions of every axis come
    from one :class:`.feedforward.FeedforwardStream` over the J B pairs
    (axis, basis), each with a unit theta, so that they are the package's
    basis functions exactly.

    Parameters
    ----------
    n_joints : int
    ts : float
        Sampling time [s].
    theta : array_like, shape (J, J B)
        Row i: input i's weights of basis b of axis j at column ``j B + b``.
    orders, differentiator, sampled_velocity
        As :class:`.feedforward.FeedforwardStream`.

    """

    def __init__(self, n_joints, ts, theta, orders=(1, 2, 4),
                 differentiator='mr', sampled_velocity=True):
        from .feedforward import FeedforwardStream, check_orders
        self.orders = check_orders(orders)
        self.n_joints = int(n_joints)
        nb = len(self.orders)
        self.theta = self._check(theta)
        self._pending = None
        unit = np.kron(np.eye(nb), np.ones((self.n_joints, 1)))
        self._basis = FeedforwardStream(self.n_joints * nb, ts, unit,
                                        self.orders, differentiator,
                                        sampled_velocity)
        self.preview = self._basis.preview
        self.width = self._basis.width
        self.superframe = self._basis.superframe
        # basis row b J + j -> Psi row j B + b
        self._order = np.arange(self.n_joints * nb).reshape(
            nb, self.n_joints).T.reshape(-1)

    def _check(self, theta):
        shape = (self.n_joints, self.n_joints * len(self.orders))
        theta = np.asarray(theta, dtype=float)
        if theta.size == shape[0] * shape[1]:
            theta = theta.reshape(shape)
        if theta.shape != shape or not np.all(np.isfinite(theta)):
            raise ConfigurationError(
                'theta must be %d x %d finite values (inputs x axes * '
                'bases), got shape %s' % (shape + (theta.shape,)))
        return theta.copy()

    def set_theta(self, theta):
        """Schedule a new Theta for the next super-frame boundary."""
        self._pending = self._check(theta)

    def push(self, x):
        """Consume the reference sample of every axis, (J, m)."""
        x = np.asarray(x, dtype=float).reshape(self.n_joints, -1)
        first, psi = self._basis.push(np.tile(x, (len(self.orders), 1)))
        psi = psi[self._order]
        out = np.empty((self.n_joints, psi.shape[1]))
        for c in range(psi.shape[1]):
            boundary = (first + c) % self.superframe == 0
            if boundary and self._pending is not None:
                self.theta, self._pending = self._pending, None
            out[:, c] = self.theta @ psi[:, c]
        return first, out
