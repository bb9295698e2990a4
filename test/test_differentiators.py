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

"""Tests of the sampled-data differentiators against closed forms."""

from fractions import Fraction
import math

import numpy as np
import pytest
from scipy.linalg import expm

from ff_snap_ros.core import differentiators as dif

TS = 5e-3


def poly_states(t, coeffs, m):
    """States [p, p', ..., p^(m-1)] of a polynomial, shape (K, m)."""
    p = np.polynomial.Polynomial(coeffs)
    return np.stack([p.deriv(j)(t) for j in range(m)], axis=-1)


def sine_states(t, amp, w, phase, m):
    """States of amp*sin(w t + phase), shape (K, m)."""
    return np.stack([amp * w ** j * np.sin(w * t + phase + j * np.pi / 2)
                     for j in range(m)], axis=-1)


def references(n, k):
    t = np.arange(k) * TS
    yield 'poly', poly_states(t, [0.3, -1.0, 2.0, 5.0, -3.0, 7.0, 1.0,
                                  -2.0][:n + 3], n)
    yield 'sine', sine_states(t, 0.01, 2 * np.pi * 3.0, 0.4, n)


def integrate_chain(psi, x0, n, ts):
    """
    Push psi through the exact ZOH n-th integrator; states per sample.

    The chain runs in time scaled by ts (state j times ts^j, input times
    ts^n), where its matrices are exact rationals, so that the harness adds
    no rounding of its own beyond a few ulps per step.
    """
    a_d, b_d, _ = dif.zoh_integrator(n, 1.0)
    scale = ts ** np.arange(n)
    x = np.empty((psi.size + 1, n))
    x[0] = x0 * scale
    for k, u in enumerate(psi):
        x[k + 1] = a_d @ x[k] + b_d * (u * ts ** n)
    return x / scale


def test_zoh_integrator_matches_matrix_exponential():
    for n in range(1, 7):
        a_c = np.diag(np.ones(n - 1), 1)
        b_c = np.zeros(n)
        b_c[-1] = 1.0
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n] = a_c
        aug[:n, n] = b_c
        e = expm(aug * TS)
        a_d, b_d, c_d = dif.zoh_integrator(n, TS)
        np.testing.assert_allclose(a_d, e[:n, :n], rtol=1e-13, atol=0)
        np.testing.assert_allclose(b_d, e[:n, n], rtol=1e-12, atol=0)
        assert c_d[0] == 1 and not c_d[1:].any()


@pytest.mark.parametrize('n', range(1, 7))
def test_state_compatibility_mr(n):
    """Definition 5: states reproduced at every frame, m = 0..n-1."""
    k = 40 * n
    for name, x in references(n, k + 1):
        psi = dif.xi_mr(x, n, TS)[:k]
        xs = integrate_chain(psi, x[0], n, TS)
        for m in range(n):
            ref = x[::n, m]
            got = xs[::n, m]
            scale = np.max(np.abs(x[:, m]))
            err = np.max(np.abs(got - ref)) / scale
            assert err <= 1e-9, (name, n, m, err)


@pytest.mark.parametrize('n', [2, 3, 4])
def test_state_compatibility_fails_for_bd(n):
    """xi_bd does not reproduce the states; quantify by how much."""
    k = 40 * n
    t = np.arange(k + 1) * TS
    x = sine_states(t, 0.01, 2 * np.pi * 3.0, 0.4, n)
    psi = dif.xi_bd(x[:, 0], n, TS)[:k]
    xs = integrate_chain(psi, x[0], n, TS)
    worst = max(np.max(np.abs(xs[n::n, m] - x[n::n, m]))
                / np.max(np.abs(x[:, m])) for m in range(n))
    # Orders of magnitude worse than the mr bound of 1e-9.
    assert worst > 1e-3, worst


def test_n2_closed_form():
    co = dif.mr_coefficients(2, TS)
    expected = np.array([[1 / TS ** 2, -1 / (2 * TS)],
                         [-1 / TS ** 2, 3 / (2 * TS)]])
    np.testing.assert_allclose(co.binv(), expected, rtol=1e-15)
    a_l, b_l = co.lifted_system()
    np.testing.assert_allclose(np.linalg.inv(b_l), expected, rtol=1e-12)
    # A~^2 in scaled time: [[1, 2], [0, 1]].
    np.testing.assert_array_equal(co.a_n, [[1.0, 2.0], [0.0, 1.0]])


def test_n4_closed_form():
    """B~ for n = 4 (Ts = 1) in exact rationals and its inverse."""
    b = np.array([[(4 - c) ** (4 - i) - (3 - c) ** (4 - i) for c in range(4)]
                  for i in range(4)], dtype=float)
    b /= np.array([math.factorial(4 - i) for i in range(4)])[:, None]
    co = dif.mr_coefficients(4, TS)
    np.testing.assert_allclose(co.binv_scaled @ b, np.eye(4), atol=1e-14)
    a_l, b_l = co.lifted_system()
    # SI matrices agree with the lifted SI system, despite cond(B) ~ 7e7.
    assert np.linalg.cond(b_l) > 1e7
    np.testing.assert_allclose(co.binv() @ b_l, np.eye(4), atol=1e-12)
    # Closed form of B~^-1 for n = 4 (time scaled by Ts), as exact
    # rationals; that it inverts B~ is checked in exact arithmetic.
    q = Fraction
    expected = [[q(1), q(-3, 2), q(11, 12), q(-1, 4)],
                [q(-3), q(11, 2), q(-15, 4), q(13, 12)],
                [q(3), q(-13, 2), q(23, 4), q(-23, 12)],
                [q(-1), q(5, 2), q(-35, 12), q(25, 12)]]
    b_exact = [[q((4 - c) ** (4 - i) - (3 - c) ** (4 - i),
                  math.factorial(4 - i)) for c in range(4)] for i in range(4)]
    prod = [[sum(expected[i][m] * b_exact[m][j] for m in range(4))
             for j in range(4)] for i in range(4)]
    assert prod == [[int(i == j) for j in range(4)] for i in range(4)]
    np.testing.assert_array_equal(
        co.binv_scaled, [[float(v) for v in row] for row in expected])
    # SI form: B^-1 = Ts^-4 B~^-1 diag(1, Ts, Ts^2, Ts^3).
    np.testing.assert_allclose(
        co.binv(), np.array(expected, dtype=float) / TS ** 4
        * TS ** np.arange(4), rtol=1e-15)


def test_lift_matches_direct_simulation():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 3)) * 0.3
    b = rng.normal(size=(3, 1))
    c = rng.normal(size=(1, 3))
    d = rng.normal(size=(1, 1))
    al, bl, cl, dl = dif.lift(a, b, c, d, 4)
    u = rng.normal(size=4)
    x0 = rng.normal(size=3)
    x, ys = x0.copy(), []
    for uk in u:
        ys.append((c @ x + d[:, 0] * uk)[0])
        x = a @ x + b[:, 0] * uk
    np.testing.assert_allclose(al @ x0 + bl @ u, x, rtol=1e-12)
    np.testing.assert_allclose(cl @ x0 + dl @ u, ys, rtol=1e-12)


@pytest.mark.parametrize('n', [1, 2, 3, 4, 5])
def test_bd_matches_definition(n):
    """xi_bd^n against the operator of eq. (12) applied literally."""
    rng = np.random.default_rng(n)
    r = np.cumsum(rng.normal(size=60))
    psi = dif.xi_bd(r, n, TS)
    rp = np.concatenate([np.full(10, r[0]), r, np.full(10, r[-1])])
    d = rp.copy()
    for _ in range(n):
        d = (d - np.roll(d, 1)) / TS       # (1 - z^-1)/Ts
    if n % 2 == 0:
        d = np.roll(d, -(n // 2))          # z^(n/2)
    else:
        d = np.roll(d, -((n + 1) // 2))    # z^((n+1)/2)
        d = 0.5 * (d + np.roll(d, 1))      # (1 + z^-1)/2
    np.testing.assert_allclose(psi[5:-5], d[15:-15], rtol=1e-12,
                               atol=1e-12 * np.max(np.abs(d[15:-15])))


def test_bd_orders_on_polynomials():
    """Even-order bd is exact on a polynomial of degree n (mid-sample)."""
    t = np.arange(50) * TS
    r = 3.0 * t ** 4
    psi = dif.xi_bd(r, 4, TS)
    np.testing.assert_allclose(psi[5:-5], 72.0, rtol=1e-6)
    psi2 = dif.xi_bd(r, 2, TS)
    # ((1-z^-1)/T)^2 z r[k] = r''(kT) + T^2/12 r''''.
    np.testing.assert_allclose(psi2[5:-5], 36 * t[5:-5] ** 2 + 6 * TS ** 2,
                               rtol=1e-6)


@pytest.mark.parametrize('n', [1, 2, 3, 4])
@pytest.mark.parametrize('kind', ['mr', 'bd'])
def test_streaming_equals_batch(n, kind):
    k = 12 * n + 3
    t = np.arange(k) * TS
    x = np.stack([sine_states(t, 0.02, 2 * np.pi * 2.0, 0.1, 4),
                  poly_states(t, [0.1, 0.5, -2.0, 3.0, 9.0], 4)])
    # The stream ends at rest, as the batch form assumes.
    rest = np.zeros((2, n + 2, 4))
    rest[:, :, 0] = x[:, -1, 0][:, None]
    xs = np.concatenate([x, rest], axis=1)
    if kind == 'mr':
        batch = dif.xi_mr(x, n, TS)
        stream = dif.MrStream(n, TS, n_joints=2)
    else:
        batch = dif.xi_bd(x[..., 0], n, TS)
        stream = dif.BdStream(n, TS, n_joints=2)
    outs = []
    for kk in range(xs.shape[1]):
        outs.append(stream.push(xs[:, kk]).copy())
    got = np.concatenate(outs, axis=1)[:, :k]
    scale = np.max(np.abs(batch))
    np.testing.assert_allclose(got, batch, rtol=0, atol=1e-12 * scale)
    # Multi-joint equals per joint.
    for j in range(2):
        single = (dif.xi_mr(x[j], n, TS) if kind == 'mr'
                  else dif.xi_bd(x[j, :, 0], n, TS))
        np.testing.assert_array_equal(single, batch[j])


def test_stream_preview_is_minimal():
    mr = dif.MrStream(4, TS)
    sizes = [mr.push(np.zeros(4)).shape[1] for _ in range(9)]
    assert sizes == [0, 0, 0, 0, 4, 0, 0, 0, 4]
    bd = dif.BdStream(4, TS)
    sizes = [bd.push(np.zeros(1)).shape[1] for _ in range(4)]
    assert sizes == [0, 0, 1, 1]
    assert dif.BdStream(3, TS).lead == 2


@pytest.mark.parametrize('bad', [0, -1, 1.5, True, 'a'])
def test_bad_order(bad):
    with pytest.raises(ValueError, match='n must be'):
        dif.mr_coefficients(bad, TS)
    with pytest.raises(ValueError, match='n must be'):
        dif.bd_taps(bad, TS)


@pytest.mark.parametrize('bad', [0.0, -1e-3, float('nan'), float('inf')])
def test_bad_ts(bad):
    with pytest.raises(ValueError, match='ts must be'):
        dif.mr_coefficients(2, bad)
    with pytest.raises(ValueError, match='ts must be'):
        dif.xi_bd(np.zeros(5), 2, bad)


def test_bad_samples():
    x = np.zeros((10, 4))
    x[3, 1] = np.nan
    with pytest.raises(ValueError, match='non-finite'):
        dif.xi_mr(x, 4, TS)
    with pytest.raises(ValueError, match='non-finite'):
        dif.xi_bd([0.0, np.inf], 2, TS)
    with pytest.raises(ValueError, match='m >= n'):
        dif.xi_mr(np.zeros((10, 2)), 4, TS)
    s = dif.MrStream(2, TS, n_joints=2)
    with pytest.raises(ValueError, match='shape'):
        s.push(np.zeros((3, 2)))
    with pytest.raises(ValueError, match='non-finite'):
        s.push(np.array([[0.0, np.nan], [0.0, 0.0]]))
    assert s.received == 0   # a rejected sample is not consumed
