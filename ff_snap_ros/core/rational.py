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
Rational basis functions: the reference's acceleration through ``1/q~(s)``.

A polynomial basis ``theta_a s^2 + theta_s s^4`` is the Taylor expansion of
``1/G``; the exact inverse of a plant with one flexible mode is rational,
``m s^2 + D s^4 / q~(s)`` with ``q~(s) = 1 + a1 s + a2 s^2`` its zero
polynomial (:mod:`.coupled`).  The rational basis (Bolder and Oomen,
"Rational basis functions in iterative learning control", 2015) keeps the
numerator linear in theta and learns the denominator ``(a1, a2)``:

``w = r'' / q~(s)``  (the filtered acceleration),

and realises ``s^2 w`` in sampled-data form by ``xi_mr^2`` on the exact
state ``[w, w']`` at the frame instants: state-compatible with the double
integrator of the rigid body it drives, as ``xi_mr^2 r`` is (the snap
basis ``xi_mr^4 r`` is the case ``q~ = 1`` on a chain of four
integrators).

Exactness.  ``1/q~`` is split into first-order terms ``R_i / (s - p_i)``.
Each state ``x_i' = p_i x_i + r''`` is integrated exactly between the
reference's snap switches (r'' is a quadratic there) by the map of
``[x_i, r'', r''', r'''']`` (the matrix exponential, in closed form by the
phi functions): a stable root forward in time from rest, a root in the
right half plane backward from the end of the reference (the stable,
non-causal inverse: with a zero at ``+p`` the filter needs a preview of a
few ``1/p``, 2 ms for the coupled stage's).
"""

import math

import numpy as np

from .errors import ConfigurationError

__all__ = ['filtered_acceleration', 'partial_fractions']


def partial_fractions(a1, a2):
    """
    Return the roots p_i and residues R_i of ``1 / (1 + a1 s + a2 s^2)``.

    ``a2 = 0`` is the first-order denominator (one root ``-1/a1``).
    """
    a1, a2 = float(a1), float(a2)
    if a2 == 0.0:
        if a1 == 0.0:
            raise ConfigurationError('q~ = 1 has no roots: use r\'\' itself')
        return np.array([-1.0 / a1]), np.array([1.0 / a1])
    p = np.roots([a2, a1, 1.0]).astype(complex)
    if abs(p[0] - p[1]) < 1e-12 * abs(p[0]):
        raise ConfigurationError('a double root of q~ is not supported')
    res = np.array([1.0 / (a2 * (p[0] - p[1])), 1.0 / (a2 * (p[1] - p[0]))])
    return p, res


def _phi(z, k):
    """Return ``phi_k(z) = sum_i z^i / (i + k)!`` (``phi_0 = e^z``)."""
    if abs(z) < 0.5:
        return sum(z ** i / math.factorial(i + k) for i in range(18))
    out = np.exp(z)
    for j in range(1, k + 1):
        out = (out - 1.0 / math.factorial(j - 1)) / z
    return out


def _piece_row(p, h):
    """
    Return the map of ``[x, r'', r''', r'''']`` to x over h, (4,).

    ``x' = p x + r''`` with r'' a quadratic: ``x(h) = e^{p h} x(0) +
    sum_j h^(j+1) phi_(j+1)(p h) r^(j+2)(0)`` (h < 0: backward).
    """
    z = p * h
    return np.array([_phi(z, 0), h * _phi(z, 1), h ** 2 * _phi(z, 2),
                     h ** 3 * _phi(z, 3)])


def _grid(sequence, times):
    """Sample times and the switches between them, sorted, unique."""
    bp = np.asarray(sequence.breakpoints, dtype=float)
    bp = bp[(bp > times[0]) & (bp < times[-1])]
    return np.unique(np.concatenate([times, bp]))


def _first_order_states(sequence, times, p):
    """``x' = p x + r''`` exactly at ``times``, (len(times),) complex."""
    grid = _grid(sequence, times)
    st = sequence.evaluate(grid)                     # (G, 5)
    mids = sequence.evaluate((grid[:-1] + grid[1:]) / 2)[:, 4]
    x = np.zeros(grid.size, dtype=complex)
    if p.real < 0:
        for g in range(grid.size - 1):
            v = np.array([x[g], st[g, 2], st[g, 3], mids[g]])
            x[g + 1] = _piece_row(p, grid[g + 1] - grid[g]) @ v
    else:
        for g in range(grid.size - 1, 0, -1):
            v = np.array([x[g], st[g, 2], st[g, 3], mids[g - 1]])
            x[g - 1] = _piece_row(p, grid[g - 1] - grid[g]) @ v
    return x[np.searchsorted(grid, times)], st[np.searchsorted(grid, times)]


def filtered_acceleration(reference, times, a1, a2):
    """
    Exact ``[w, w']`` of ``w = r'' / (1 + a1 s + a2 s^2)`` at ``times``.

    Parameters
    ----------
    reference : MultiJointReference
        The planned reference (its ``sequences``, each with
        ``breakpoints`` and ``evaluate``), at rest before its start and
        after its end.
    times : array_like, shape (K,)
        Increasing instants [s]; the last should be at rest for a root in
        the right half plane (the backward integration starts there).
    a1, a2 : float
        The denominator's coefficients [s], [s^2].

    Returns
    -------
    ndarray, shape (J, K, 2)

    """
    times = np.asarray(times, dtype=float)
    roots, res = partial_fractions(a1, a2)
    out = []
    for seq in reference.sequences:
        w = np.zeros((times.size, 2), dtype=complex)
        for p, r in zip(roots, res):
            x, st = _first_order_states(seq, times, p)
            w[:, 0] += r * x
            w[:, 1] += r * (p * x + st[:, 2])
        out.append(w.real)
    return np.stack(out)


# ---------------------------------------------------------------------------
# Discrete-time rational bases: the sampling zeros in the denominator.
# ---------------------------------------------------------------------------

def sampled_transfer(model, ts):
    """
    Return ``N_d(z), D_d(z)`` of the ZOH-discretised single-input model.

    Highest power first; ``G_d(z) = N_d / D_d`` maps u[k] to y[k] (one
    sample of delay: deg N_d = deg D_d - 1 for a rigid body with modes).
    """
    from scipy import signal
    from .plant import discretize
    phi, gam, c = discretize(model, ts)
    num, den = signal.ss2tf(phi, gam[:, None], c[None], 0.0)
    return np.trim_zeros(np.atleast_2d(num)[0], 'f'), np.asarray(den)


def stable_inverse(v, roots):
    """
    Return ``y`` with ``prod_i (z - z_i) y = v``, stably, shape of v.

    A root inside the unit circle is run forward from rest, one outside
    backward from rest at the end (non-causal; it needs ``v`` to be at
    rest at its end).  The roots must be distinct and off the unit circle.
    """
    from scipy.signal import lfilter
    roots = np.asarray(roots, dtype=complex).reshape(-1)
    v = np.asarray(v, dtype=float)
    y = np.zeros(v.shape, dtype=complex)
    for i, z in enumerate(roots):
        others = np.delete(roots, i)
        res = 1.0 / np.prod(z - others) if others.size else 1.0
        if abs(abs(z) - 1.0) < 1e-9:
            raise ConfigurationError('a root on the unit circle: %r' % z)
        if abs(z) < 1.0:
            x = lfilter([0.0, 1.0], [1.0, -z], v, axis=-1)
        else:
            rev = v[..., ::-1]
            x = lfilter([-1.0 / z], [1.0, -1.0 / z], rev, axis=-1)[..., ::-1]
        y += res * x
    return y.real


def forward_difference(r, n, ts):
    """Return ``((z - 1) / Ts)^n r`` along the last axis (r[k .. k+n])."""
    out = np.asarray(r, dtype=float)
    for _ in range(n):
        out = np.concatenate([out[..., 1:] - out[..., :-1],
                              np.zeros(out.shape[:-1] + (1,))], axis=-1)
        out = out / ts
    return out


def sampled_rational_bases(r, ts, orders, roots):
    """
    Return the bases ``((z - 1)/Ts)^n r / N~(z)``, shape (B,) + r.shape.

    ``N~(z) = prod (z - z_i) / prod (1 - z_i)`` (unit gain at z = 1): the
    learned denominator; with the model's sampling zeros (the roots of
    ``N_d``) and :func:`sampled_theta` the feedforward is the exact
    on-sample inverse ``D_d / N_d`` of the ZOH model.
    """
    roots = np.asarray(roots, dtype=complex)
    gain = np.prod(1.0 - roots).real
    return np.stack([stable_inverse(forward_difference(r, n, ts), roots)
                     * gain for n in orders])


def sampled_theta(model, ts, orders):
    """
    Return the physical theta of :func:`sampled_rational_bases` and roots.

    ``D_d(z) = sum_n d_n (z - 1)^n``; ``theta_n = d_n Ts^n / N_d(1)``
    (theta_2 is the mass seen through the ZOH, m for a rigid body).

    Returns
    -------
    theta : ndarray, shape (B,)
    roots : ndarray
        The sampling zeros (roots of N_d).

    """
    num, den = sampled_transfer(model, ts)
    # Coefficients of den in powers of (z - 1): Taylor expansion at z = 1.
    poly = np.poly1d(den)
    coef, fact = [], 1.0
    for n in range(len(den)):
        coef.append(poly.deriv(n)(1.0) / fact if n else poly(1.0))
        fact *= n + 1
    gain = np.polyval(num, 1.0)
    theta = np.array([coef[n] * ts ** n / gain if n < len(coef) else 0.0
                      for n in orders])
    return theta, np.roots(num)
