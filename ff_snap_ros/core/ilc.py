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
Norm-optimal iterative learning control with basis functions.

Trial j runs the loop with ``u_ff = Psi theta_j`` and measures the error
``e_j``.  Because the loop is linear, ``e_{j+1} = e_j - G (theta_{j+1} -
theta_j)`` with ``G = J Psi``: J maps a feedforward sequence to the error,
Psi holds the basis functions (Bolder et al., 2014).  The update minimises

``||e_{j+1}||^2_We + ||theta_{j+1}||^2_Wt + ||theta_{j+1} - theta_j||^2_Wd``

and has the closed form ``theta_{j+1} = Q theta_j + L e_j`` with
``R = G' We G + Wt + Wd``, ``Q = R^-1 (G' We G + Wd)``, ``L = R^-1 G' We``.
Its fixed point is the regularised least-squares optimum
``(G' We G + Wt)^-1 G' We e_0``; with the true G, the iteration converges iff
the spectral radius of ``Q - L G = R^-1 Wd`` is below 1.

Weights.  ``We`` is a scalar or one weight per error point.  ``Wt`` and
``Wd`` are given *relative* to the basis functions' own energy: the
matrices used are ``w * diag(G' We G)``, so a weight of 0.1 means the same
for a snap basis (huge numbers) as for a velocity basis.

G, two ways.
1. Model-based (:func:`model_gradient`): the lifted sampled-data closed
   loop of the nominal plant and K, simulated once per basis function with
   that basis function as the feedforward and the reference at rest,
   including the 250 us output grid.
2. Data-driven: the same trial on the real loop, one per basis function
   (see :func:`ff_snap_ros.core.loop.run` with ``injection=True``).

Either way each column is the response to the whole basis signal.  The mr
basis functions are periodically time-varying (period n): ``J xi_mr r`` is
not ``xi_mr J r``, so the shortcut of differentiating the response to the
reference instead (valid only for time-invariant differentiators) is wrong
for mr (``test_ilc.py`` shows by how much).

The lower bound (:func:`lower_bound`): norm-optimal ILC with one free
feedforward value per sample, the least error any feedforward through this
ZOH loop can reach.
"""

import dataclasses
from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError

__all__ = ['Learner', 'converged', 'divergence_check', 'lower_bound',
           'model_gradient', 'trial_error']


def trial_error(result, on_sample=False):
    """
    Error vector of one trial: e(t) on the fine grid, or e[k] only.

    Parameters
    ----------
    result : LoopResult or dict
        An offline result or a logger run record.
    on_sample : bool
        Keep only the on-sample points ``k Ts``.

    Returns
    -------
    e : ndarray, shape (J * M,)
        Joints concatenated.

    """
    if isinstance(result, dict):
        e, n = result['e_fine'], int(result['substeps'])
    else:
        e, n = result.e_fine, result.substeps
    e = np.atleast_2d(e)
    if on_sample:
        e = e[:, ::n]
    return e.reshape(-1)


def _weights(we, size):
    we = np.asarray(we, dtype=float)
    if we.ndim == 0:
        we = np.full(size, float(we))
    if we.shape != (size,) or not np.all(np.isfinite(we)) or np.any(we < 0):
        raise ConfigurationError(
            'We must be a scalar or %d non-negative finite '
            'weights' %
            size)
    return we


@dataclass
class Learner:
    """
    The norm-optimal update for one gradient G.

    Parameters
    ----------
    gradient : ndarray, shape (M, B)
        ``G = J Psi``: the error change per unit of each theta entry.
    we : float or ndarray, shape (M,)
        Error weight.
    w_theta, w_delta : float
        Relative weights of ``||theta||^2`` and ``||theta - theta_j||^2``.

    Raises
    ------
    ValueError
        Weights that make R indefinite or the iteration diverge (spectral
        radius >= 1), with the radius in the message.

    """

    gradient: np.ndarray
    we: object = 1.0
    w_theta: float = 0.0
    w_delta: float = 0.0

    def __post_init__(self):
        """Build Q and L (in column-scaled form) and check convergence."""
        g = np.asarray(self.gradient, dtype=float)
        if g.ndim != 2 or not np.all(np.isfinite(g)):
            raise ConfigurationError('gradient must be a finite (M, B) matrix')
        self.gradient = g
        we = _weights(self.we, g.shape[0])
        for name in ('w_theta', 'w_delta'):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ConfigurationError(
                    '%s must be finite, got %r' %
                    (name, v))
        gw = g * we[:, None]
        gtg = g.T @ gw
        energy = np.diag(gtg).copy()
        if np.any(energy <= 0):
            raise ConfigurationError(
                'a basis function does not affect the weighted '
                'error (zero column of G)')
        # Scale theta by 1/sqrt(energy): every column of G has unit energy.
        s = 1.0 / np.sqrt(energy)
        gtg_s = gtg * s[:, None] * s[None, :]
        wt = self.w_theta * np.eye(g.shape[1])
        wd = self.w_delta * np.eye(g.shape[1])
        r = gtg_s + wt + wd
        eig = np.linalg.eigvalsh((r + r.T) / 2)
        if eig.min() <= 1e-12 * eig.max():
            raise ConfigurationError(
                'weights make R = G\'WeG + Wt + Wd singular or '
                'indefinite (smallest eigenvalue %.3g): choose '
                'w_theta, w_delta >= 0' %
                eig.min())
        rinv = np.linalg.inv(r)
        self._scale = s
        self._q = rinv @ (gtg_s + wd)                      # scaled
        self._l = (rinv @ (g * s[None, :]).T) * we[None, :]  # scaled
        self.radius = divergence_check(self._q - self._l @ (g * s[None, :]))

    @property
    def q(self):
        """Return Q in physical units (theta_{j+1} = Q theta_j + L e_j)."""
        s = self._scale
        return (self._q * s[:, None]) / s[None, :]

    @property
    def l(self):  # noqa: E743 -- the letter of the literature
        """Return L in physical units."""
        return self._l * self._scale[:, None]

    def update(self, theta, error):
        """
        One trial's update.

        Parameters
        ----------
        theta : ndarray, shape (B,)
            theta_j.
        error : ndarray, shape (M,)
            e_j of the trial run with theta_j.

        Returns
        -------
        ndarray, shape (B,)
            theta_{j+1}.

        """
        theta = np.asarray(theta, dtype=float)
        error = np.asarray(error, dtype=float)
        if theta.shape != (self.gradient.shape[1],):
            raise ConfigurationError(
                'theta must have %d entries'
                % self.gradient.shape[1])
        if error.shape != (self.gradient.shape[0],):
            raise ConfigurationError(
                'error must have %d entries, got %s'
                % (self.gradient.shape[0], error.shape))
        if not np.all(np.isfinite(error)):
            raise ConfigurationError('error contains non-finite values')
        s = self._scale
        return s * (self._q @ (theta / s) + self._l @ error)

    def optimum(self, e0):
        """Return the fixed point ``(G'WeG + Wt)^-1 G'We e0`` for e0 at theta=0."""
        g = self.gradient
        we = _weights(self.we, g.shape[0])
        s = self._scale
        gs = g * s[None, :]
        a = gs.T @ (gs * we[:, None]) + self.w_theta * np.eye(g.shape[1])
        return s * np.linalg.solve(a, gs.T @ (we * e0))


def divergence_check(iteration):
    """Return the spectral radius of the iteration matrix, or raise if >= 1."""
    rho = float(np.max(np.abs(np.linalg.eigvals(iteration))))
    if not rho < 1.0:
        raise ConfigurationError(
            'these weights make the ILC iteration diverge: '
            'spectral radius %.4f >= 1' %
            rho)
    return rho


def model_gradient(setup, orders, differentiator, on_sample=False,
                   injection_run=None, reference=None):
    """
    Model-based G = J Psi from the nominal closed loop.

    One simulation per basis function: that basis function (theta = unit
    vector) as the feedforward, the reference held at rest; the error is
    then ``-J Psi_b``, on the fine grid (or on-sample).

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The experiment; its *nominal* model is simulated (no mismatch, no
        noise).
    orders : sequence of int
        Basis derivative orders.
    differentiator : str
        The comparison method (:data:`.methods.METHODS`) whose
        differentiator makes the basis functions.
    on_sample : bool
        Only the on-sample error.
    injection_run : callable, optional
        ``f(setup, b) -> e`` running the injection trial of basis b
        (default: the offline loop on the nominal model).
    reference : optional
        Another reference than the setup's for the basis functions (see
        :func:`ff_snap_ros.core.loop.run`).

    Returns
    -------
    G : ndarray, shape (J * M, J * B)
        Block diagonal: rows joint-major (as :func:`trial_error`), columns
        joint-major (as feedforward_node's flat ``theta``).

    """
    from . import loop
    nominal = nominal_setup(setup)
    b_count = len(orders)
    jj = setup.n_joints
    cols = []
    for b in range(b_count):
        if injection_run is None:
            theta = np.zeros((jj, b_count))
            theta[:, b] = 1.0
            res = loop.run_method(nominal, differentiator, theta=theta,
                                  orders=orders, injection=True,
                                  reference=reference)
            e = trial_error(res, on_sample)
        else:
            e = injection_run(nominal, b)
        cols.append(-e.reshape(jj, -1))           # (J, M) per joint
    m = cols[0].shape[1]
    # Joints are independent: G is block diagonal, theta joint-major.
    g = np.zeros((jj * m, jj * b_count))
    for j in range(jj):
        for b in range(b_count):
            g[j * m:(j + 1) * m, j * b_count + b] = cols[b][j]
    return g


def nominal_setup(setup):
    """
    Return a copy of the setup whose true plant is its nominal model.

    No per-joint mismatch, no measurement effects; every other field (and
    any field added later) is kept.
    """
    from .plant import PlantOptions
    return dataclasses.replace(setup, plant=setup.nominal, mass_scale=(),
                               frequency_scale=(), options=PlantOptions())


def lower_bound(setup, on_sample=False, plant='nominal', reference=None):
    """
    Least error of any feedforward: one free u_ff value per sample.

    J is the (block-Toeplitz) lifted map from u_ff[k] to the error, built
    from one impulse response of the nominal loop; e_0 is the
    feedback-only error.  The least-squares ``u*`` minimises
    ``||e_0 - J u||``.

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The experiment (its nominal model is used).
    on_sample : bool
        Minimise the on-sample error only (the intersample error is then
        still reported by the caller from a run with ``u*``).
    plant : {'nominal', 'true'}
        Whose loop: the nominal model's (what a user can compute) or the
        simulated true plant's (the bound of the loop the trials run on).
    reference : optional
        Another reference than the setup's (see
        :func:`ff_snap_ros.core.loop.run`).

    Returns
    -------
    u_star : ndarray, shape (J, K)
    e_star : ndarray, shape (J, M)
        The error that remains (fine grid, or on-sample).

    """
    from . import loop
    if plant not in ('nominal', 'true'):
        raise ConfigurationError(
            "plant must be 'nominal' or 'true', got %r"
            % (plant,))
    nominal = nominal_setup(setup) if plant == 'nominal' else setup
    kk, n = setup.samples, setup.substeps
    e0 = loop.run(nominal, reference=reference).e_fine
    imp = np.zeros((setup.n_joints, kk))
    imp[:, 0] = 1.0
    h = -loop.run(nominal, loop.ArrayFeedforward(imp),
                  injection=True).e_fine              # (J, K N)
    step = 1 if on_sample else n
    if on_sample:
        e0, h = e0[:, ::n], h[:, ::n]
    m = e0.shape[1]
    u_star = np.zeros((setup.n_joints, kk))
    e_star = np.zeros_like(e0)
    for j in range(setup.n_joints):
        jm = np.zeros((m, kk))
        for k in range(kk):
            jm[k * step:, k] = h[j, :m - k * step]
        u, *_ = np.linalg.lstsq(jm, e0[j], rcond=None)
        u_star[j] = u
        e_star[j] = e0[j] - jm @ u
    return u_star, e_star


def converged(setup, orders, differentiator, on_sample=False,
              reference=None, plant='true'):
    """
    Where norm-optimal ILC converges (We = 1, Wt = 0), without iterating.

    The fixed point ``(G' G)^-1 G' e_0`` with the exact gradient of the
    loop the trials run on (``plant='true'``: the data-driven gradient of
    the simulated plant, mismatch included) or of the nominal model.

    Returns
    -------
    theta : ndarray, shape (J, B)
    gradient : ndarray, shape (J M, J B)

    """
    from . import loop
    if plant not in ('nominal', 'true'):
        raise ConfigurationError(
            "plant must be 'nominal' or 'true', got %r" % (plant,))
    base = nominal_setup(setup)
    if plant == 'true':
        base = setup

    def injection(_, b):
        theta = np.zeros((setup.n_joints, len(orders)))
        theta[:, b] = 1.0
        return trial_error(loop.run_method(
            base, differentiator, theta=theta, orders=orders,
            injection=True, reference=reference), on_sample)
    g = model_gradient(setup, orders, differentiator, on_sample,
                       injection_run=injection)
    e0 = trial_error(loop.run(base, reference=reference), on_sample)
    theta = Learner(g).optimum(e0)
    return theta.reshape(setup.n_joints, len(orders)), g
