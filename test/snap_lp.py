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
Independent optimiser for the tests: an LP over piecewise-constant snap.

For a duration ``T`` the largest rest-to-rest distance with the bounds
``|r'| <= v``, ``|r''| <= a``, ``|r'''| <= j``, ``|r''''| <= d`` is a
linear programme once snap is piecewise constant on a grid: the state
``(r, r', r'', r''')`` at every grid point is linear in the snaps (exact
integration), the bounds are checked there, and the end must be at rest.
:func:`min_time` bisects on ``T`` for the shortest ``T`` whose largest
distance reaches ``p``.

Only the half ``[0, T/2]`` is solved, with the end condition
``r''(T/2) = 0``; the other half is the mirror ``u(T - t) = -u(t)``.  This
loses nothing: if ``u`` is feasible so is ``-u(T - t)`` (same bounds, same
distance), and so is their mean, which is antisymmetric (the constraints
are convex and the dynamics linear).

Between grid points ``r'`` and ``r''`` can exceed their grid values, so
the LP alone is a slight relaxation.  :func:`certify` computes the exact
peaks of the LP's profile and the time scale ``lam >= 1`` that makes it
feasible everywhere (derivative ``n`` scales by ``lam**-n``, the distance
is unchanged): ``lam * T`` is then the duration of a profile that keeps
every bound at every instant, an upper bound on the optimum.  This module
does not use the planner; ``t_ref`` and ``knee`` only place the grid and
the bisection bracket.
"""

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import coo_matrix

__all__ = ['certify', 'max_distance', 'min_time']


def _step(h, s, state):
    """Exact state after ``h`` at constant snap ``s`` (arrays broadcast)."""
    x0, v0, a0, j0 = state
    return (x0 + h * (v0 + h * (a0 / 2 + h * (j0 / 6 + h * s / 24))),
            v0 + h * (a0 + h * (j0 / 2 + h * s / 6)),
            a0 + h * (j0 + h * s / 2),
            j0 + h * s)


def max_distance(T, v, a, j, d, n, time_limit=None):
    """
    Largest distance in time ``T`` over ``n`` snap intervals on ``T/2``.

    Sparse LP, every unknown in units of its bound: the snaps ``u_k`` (d)
    and the states ``(r, r', r'', r''')`` at grid points 1..n
    (``v T/2``, v, a, j).  Returns ``(distance, snaps, edges)`` of the
    half, or ``(-inf, None, None)`` when HiGHS finds no solution.  With
    ``time_limit`` [s], HiGHS stops there and TimeoutError is raised.
    """
    tau = T / 2
    h = tau / n
    scale = np.array([v * tau, v, a, j, d])
    nv = 5 * n
    coef = np.array([[1, h, h * h / 2, h ** 3 / 6, h ** 4 / 24],
                     [0, 1, h, h * h / 2, h ** 3 / 6],
                     [0, 0, 1, h, h * h / 2],
                     [0, 0, 0, 1, h]])
    coef = coef * scale[None, :] / scale[:4, None]
    k = np.arange(n)
    rows, cols, vals = [], [], []
    for c in range(4):
        r = 4 * k + c
        rows += [r, r]                      # -state_k + coef * u_k
        cols += [n + 4 * k + c, k]
        vals += [np.full(n, -1.0), np.full(n, coef[c, 4])]
        for c2 in range(c, 4):              # + coef * state_{k-1}
            rows.append(r[1:])
            cols.append(n + 4 * (k[1:] - 1) + c2)
            vals.append(np.full(n - 1, coef[c, c2]))
    rows.append([4 * n])                    # acceleration 0 at T/2
    cols.append([n + 4 * (n - 1) + 2])
    vals.append([1.0])
    a_eq = coo_matrix((np.concatenate(vals), (np.concatenate(rows),
                                              np.concatenate(cols))),
                      shape=(4 * n + 1, nv)).tocsr()
    b_eq = np.zeros(4 * n + 1)
    # r', r'' also inside each interval (at 1/4, 1/2, 3/4): the LP is then
    # a much tighter relaxation (what is left, certify() accounts for)
    urows, ucols, uvals = [], [], []
    nrow = 0
    for theta in (0.25, 0.5, 0.75):
        t = theta * h
        inside = ((1, [(1, 1.0), (2, t), (3, t * t / 2), (4, t ** 3 / 6)]),
                  (2, [(2, 1.0), (3, t), (4, t * t / 2)]))
        for c, terms in inside:
            for sign in (1.0, -1.0):
                r = nrow + k
                for c2, w in terms:
                    w = sign * w * scale[c2] / scale[c]
                    if c2 == 4:
                        urows.append(r)
                        ucols.append(k)
                        uvals.append(np.full(n, w))
                    else:               # state at the interval start
                        urows.append(r[1:])
                        ucols.append(n + 4 * (k[1:] - 1) + c2)
                        uvals.append(np.full(n - 1, w))
                nrow += n
    a_ub = coo_matrix((np.concatenate(uvals), (np.concatenate(urows),
                                               np.concatenate(ucols))),
                      shape=(nrow, nv)).tocsr()
    b_ub = np.ones(nrow)
    bounds = ([(-1.0, 1.0)] * n
              + [(None, None), (-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0)] * n)
    c = np.zeros(nv)
    c[n + 4 * (n - 1)] = -1.0
    options = {} if time_limit is None else {'time_limit': time_limit}
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq,
                  bounds=bounds, method='highs', options=options)
    if res.status == 1 and time_limit is not None:
        raise TimeoutError('HiGHS stopped at its limit of %g s' % time_limit)
    if res.status != 0:
        return -np.inf, None, None
    return (2 * v * tau * -res.fun, res.x[:n] * d,
            np.linspace(0.0, tau, n + 1))


def certify(snaps, edges, v, a, j, d):
    """
    Exact peaks of the mirrored LP profile: the time scale ``lam >= 1``.

    Each interval's extrema are where the next derivative vanishes
    (closed-form roots); the mirror half has the same magnitudes.
    """
    h = np.diff(edges)
    n = len(h)
    st = [np.zeros(n) for _ in range(4)]
    cur = (0.0, 0.0, 0.0, 0.0)
    for k in range(n):
        for c in range(4):
            st[c][k] = cur[c]
        cur = _step(h[k], snaps[k], cur)
    x0, v0, a0, j0 = st
    s = snaps
    pj = np.max(np.abs(np.concatenate([j0, [cur[3]]])))
    cand_a = [np.zeros(n), h]
    with np.errstate(divide='ignore', invalid='ignore'):
        tz = np.where(s != 0, -j0 / s, -1.0)
        cand_a.append(tz)
        disc = j0 * j0 - 2 * s * a0
        sq = np.sqrt(np.maximum(disc, 0.0))
        r1 = np.where((s != 0) & (disc >= 0), (-j0 + sq) / s, -1.0)
        r2 = np.where((s != 0) & (disc >= 0), (-j0 - sq) / s, -1.0)
        r3 = np.where((s == 0) & (j0 != 0), -a0 / j0, -1.0)
    pa = pv = 0.0
    for t in cand_a:
        ok = (t >= 0) & (t <= h)
        _, _, at, _ = _step(np.where(ok, t, 0.0), s, st)
        pa = max(pa, np.max(np.abs(np.where(ok, at, 0.0))))
    for t in (np.zeros(n), h, r1, r2, r3):
        ok = (t >= 0) & (t <= h)
        _, vt, _, _ = _step(np.where(ok, t, 0.0), s, st)
        pv = max(pv, np.max(np.abs(np.where(ok, vt, 0.0))))
    return max(1.0, pv / v, np.sqrt(pa / a), np.cbrt(pj / j),
               np.max(np.abs(s)) / d)


def min_time(p, v, a, j, d, t_ref, n=150, knee=1.0, rtol=1e-5,
             bracket=(0.95, 1.01), max_n=800, full=False, time_limit=None):
    """
    Shortest grid-feasible ``T`` for distance ``p`` (bisection).

    The grid step is ``knee * t_ref / (2 n)``: ``n`` intervals over the
    part ``knee`` of the half that is not cruising (``knee = 1``: the
    whole half), at most ``max_n`` intervals (a coarser grid only makes
    the LP's ``T`` longer).  Returns ``(lam * T, T, lam)``
    (:func:`certify`), and with ``full`` also the half's snaps and grid
    edges (to integrate the certified profile again).  ``time_limit``:
    per LP (:func:`max_distance`).
    """
    p = abs(p)
    step = knee * t_ref / (2 * n)

    def size(T):
        return int(min(max(n, np.ceil(T / 2 / step)), max_n))

    def feasible(T):
        return max_distance(T, v, a, j, d, size(T), time_limit)[0] >= p

    lo, hi = bracket[0] * t_ref, bracket[1] * t_ref
    for _ in range(40):
        if feasible(hi):
            break
        lo, hi = hi, hi * 1.2
    for _ in range(40):
        if not feasible(lo):
            break
        hi, lo = lo, lo * 0.8
    while hi - lo > rtol * hi:
        mid = (lo + hi) / 2
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    _, snaps, edges = max_distance(hi, v, a, j, d, size(hi), time_limit)
    lam = certify(snaps, edges, v, a, j, d)
    if full:
        return lam * hi, hi, lam, snaps, edges
    return lam * hi, hi, lam


def half_distance(snaps, edges):
    """Return ``(r, r'')`` at the end of the half, integrated exactly."""
    state = (0.0, 0.0, 0.0, 0.0)
    for s, h in zip(snaps, np.diff(edges)):
        state = _step(h, s, state)
    return state[0], state[2]
