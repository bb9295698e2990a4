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

"""Tests of the linearly parameterised feedforward and its streaming form."""

import numpy as np
import pytest

from ff_snap_ros.core import differentiators as dfm
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import plant as pl
from ff_snap_ros.core import trajectory as tr

TS = 5e-3


def reference(joints=2, k=300):
    seqs = [tr.plan_sequence([0.05 * (j + 1), -0.05 * (j + 1)], 0.5, 20.0,
                             2000.0, 4e5, dwell=0.1, delay=0.02)
            for j in range(joints)]
    ref = tr.MultiJointReference(seqs)
    return ref.evaluate(np.arange(k) * TS)


def run_stream(stream, x):
    out = np.zeros((x.shape[0], x.shape[1]))
    for k in range(x.shape[1]):
        first, vals = stream.push(x[:, k])
        for c in range(vals.shape[1]):
            if first + c < x.shape[1]:
                out[:, first + c] = vals[:, c]
    return out


def bd_rounding(x, theta, orders):
    """
    Bound on |stream - batch| of the bd feedforward, per joint, from rounding.

    Each basis function ``psi_n[k] = sum_i w_i r[k + off_i]`` is a sum of
    ``L`` taps (``bd_taps``): the batch adds them tap by tap over the whole
    reference, the stream takes one dot product of its history.  Each is
    off from the exact sum by at most ``(L - 1) eps sum_i |w_i r_i|`` (the
    bound of a float sum of L terms), so the two differ by at most twice
    that, with ``|r_i| <= max |r|`` and ``sum |w_i| = sum |c| / Ts^n``,
    ``sum |c| = 2^n``: the 4th difference ``[1, -4, 6, -4, 1]`` amplifies
    rounding by 16 over Ts^4, a position of 0.1 read at Ts = 5 ms is 2.6e9
    times its eps.  Times ``|theta_n|``, summed over the orders; plus the
    rounding of ``u = psi theta`` itself (``B`` products added, each way).
    Order 1 is the sampled r' (no taps, no difference).  A worst case: the
    differences seen are 1/25 of it, where the constant 1e-12 of the
    largest u_ff this used to allow left 1.3x (and failed once).
    """
    eps = np.finfo(float).eps
    rmax = np.max(np.abs(x[..., 0]), axis=-1)                   # (J,)
    bound = np.zeros(len(theta))
    for b, n in enumerate(orders):
        if n > 1:
            _, w = dfm.bd_taps(n, TS)
            bound += (np.abs(theta[:, b]) * 2 * (len(w) - 1) * eps
                      * np.abs(w).sum() * rmax)
    psi = ffm.basis(x, TS, orders, 'bd')                        # (J, K, B)
    terms = np.abs(psi * theta[:, None, :]).sum(axis=-1).max(axis=-1)
    return bound + 2 * len(orders) * eps * terms


@pytest.mark.parametrize('diff', ['mr', 'bd', 'sampled'])
@pytest.mark.parametrize('orders', [(1, 2, 4), (1, 2, 3, 4), (2,)])
def test_stream_equals_batch(diff, orders):
    x = reference()
    theta = np.array([[0.01, 4e-4, 3e-9, 1e-7][:len(orders)],
                      [0.02, 8e-4, 6e-9, 2e-7][:len(orders)]])
    batch = ffm.feedforward(x, theta, TS, orders, diff)
    stream = ffm.FeedforwardStream(2, TS, theta, orders, diff)
    got = run_stream(stream, x)
    valid = x.shape[1] - stream.preview - stream.superframe
    if diff == 'bd':                       # from the taps' conditioning
        atol = bd_rounding(x, theta, orders)[:, None]
        assert np.all(atol <= 1e-10 * np.max(np.abs(batch)))  # rounding
    else:                # 1/13 of it seen at most (mr: lifted, not taps)
        atol = 1e-12 * np.max(np.abs(batch))
    assert np.all(np.abs(got[:, :valid] - batch[:, :valid]) <= atol)
    # Multi-joint equals per joint.
    single = ffm.feedforward(x[1], theta[1], TS, orders, diff)
    np.testing.assert_array_equal(single, batch[1])


def test_preview_and_superframe():
    s = ffm.FeedforwardStream(1, TS, [0.0, 1.0, 1.0], (1, 2, 4), 'mr')
    assert s.preview == 4 and s.superframe == 4
    s = ffm.FeedforwardStream(1, TS, [0.0, 1.0, 1.0, 1.0], (1, 2, 3, 4),
                              'mr')
    assert s.superframe == 12
    assert ffm.preview_samples((1, 2, 4), 'bd') == 2
    assert ffm.preview_samples((1, 2, 3, 4), 'bd') == 2
    assert ffm.preview_samples((1, 2, 4), 'sampled') == 0


def test_theta_change_applies_at_superframe_boundary():
    x = reference(joints=1)
    th0 = np.array([[0.0, 4e-4, 3e-9]])
    th1 = 2 * th0
    stream = ffm.FeedforwardStream(1, TS, th0)
    outs = {}
    for k in range(x.shape[1]):
        if k == 11:
            emitted = stream.emitted
            stream.set_theta(th1)
        first, vals = stream.push(x[:, k])
        for c in range(vals.shape[1]):
            outs[first + c] = vals[0, c]
    first_new = -(-emitted // 4) * 4       # next frame boundary
    assert first_new >= emitted
    b0 = ffm.feedforward(x, th0, TS)[0]
    b1 = ffm.feedforward(x, th1, TS)[0]
    assert np.abs(b1[first_new - 4:first_new + 4]).max() > 0
    for k in sorted(outs):
        expect = b0[k] if k < first_new else b1[k]
        assert abs(outs[k] - expect) <= 1e-12 * abs(b1).max(), k


def test_bad_theta_is_rejected_and_nothing_changes():
    s = ffm.FeedforwardStream(2, TS, np.zeros((2, 3)))
    for bad in ([1.0, 2.0], np.full((2, 3), np.nan), np.zeros((3, 3))):
        with pytest.raises(ValueError, match='theta'):
            s.set_theta(bad)
    assert s._pending is None
    s.set_theta(np.arange(6.0))     # flat, joint-major
    assert s._pending.shape == (2, 3)


def test_bad_arguments():
    with pytest.raises(ValueError, match='orders'):
        ffm.check_orders([2, 1])
    with pytest.raises(ValueError, match='orders'):
        ffm.check_orders([0, 2])
    with pytest.raises(ValueError, match='differentiator'):
        ffm.FeedforwardStream(1, TS, [1.0], (2,), 'zz')
    s = ffm.FeedforwardStream(1, TS, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match='non-finite'):
        s.push([np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match='shape'):
        s.push(np.zeros((2, 5)))
    assert s.received == 0


def test_physical_theta_paper():
    th = ffm.physical_theta(pl.ModalModel())
    assert th[0] == 0.0 and th[1] == 4e-4
    assert th[2] == pytest.approx(4e-4 / (2 * np.pi * 54) ** 2, rel=1e-15)
    three = pl.ModalModel(m=1.0, k=(-1.0, 1.0, -1.0), zeta=(0.0, 0.0, 0.0),
                          omega=(1.0, 2.0, 4.0), viscous=0.5)
    th = ffm.physical_theta(three, (1, 2, 3, 4))
    np.testing.assert_allclose(th, [0.5, 1.0, 0.0, 1 - 0.25 + 1 / 16])
