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


"""The registries: differentiators, comparison methods, indexed streams."""

from ff_snap_ros.core import differentiators as dif
from ff_snap_ros.core import experiment, loop, methods
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core.errors import ConfigurationError
import numpy as np
import pytest

TS = 5e-3


def reference(k=80):
    setup = experiment.paper_setup(n_joints=2, scale=(1.0, -2.0))
    return np.transpose(setup.reference.evaluate(np.arange(k) * TS),
                        (1, 0, 2))                    # (K, J, 5)


def test_registry_lists_the_three_and_refuses_others():
    assert set(dif.DIFFERENTIATORS) == {'mr', 'bd', 'sampled'}
    for name, d in dif.DIFFERENTIATORS.items():
        assert d.name == name and d.label
        assert dif.differentiator(name) is d
    with pytest.raises(ConfigurationError, match='one of'):
        dif.differentiator('xx')


@pytest.mark.parametrize('name', ['mr', 'bd', 'sampled'])
def test_each_differentiator_streams_its_batch(name):
    """For every order, stream == batch, with the declared preview."""
    x = reference(60)
    d = dif.differentiator(name)
    for n in (1, 2, 3, 4):
        batch = d.batch(np.transpose(x, (1, 0, 2)), n, TS)   # (J, K)
        s = d.stream(n, TS, 2)
        got = np.full((2, 60), np.nan)
        for k in range(60):
            out = s.consume(x[k])
            c = out.shape[1]
            got[:, s.emitted - c:s.emitted] = out
            # psi[i] is defined once sample i + preview has arrived.
            assert s.emitted >= k + 1 - d.preview(n)
        ok = ~np.isnan(got[0])
        assert ok.sum() >= 60 - d.preview(n) - d.frame(n)
        np.testing.assert_allclose(got[:, ok], batch[:, ok], rtol=1e-12,
                                   atol=1e-12 * np.abs(batch).max())


class _Central(dif.Differentiator):
    """A test-only differentiator: the sampled derivative, delayed by one."""

    name = 'test_central'
    label = 'test'

    def preview(self, n):
        return 0

    def width(self, n):
        return n + 1

    def batch(self, x, n, ts):
        return np.asarray(x)[..., n]

    def stream(self, n, ts, n_joints):
        return dif.SampledStream(n, ts, n_joints)


def test_a_new_differentiator_is_one_class_and_one_registry_line(
        monkeypatch):
    """Register a class: the stream, batch and loop use it unchanged."""
    monkeypatch.setitem(dif.DIFFERENTIATORS, 'test_central', _Central())
    x = reference(40)
    theta = np.array([[0.0, 4e-4, 3.4e-9]] * 2)
    batch = ffm.feedforward(np.transpose(x, (1, 0, 2)), theta, TS,
                            differentiator='test_central')
    ref = ffm.feedforward(np.transpose(x, (1, 0, 2)), theta, TS,
                          differentiator='sampled')
    np.testing.assert_array_equal(batch, ref)
    monkeypatch.setitem(methods.METHODS, 'test_central', methods.Method(
        'test_central', 'test', 'test_central'))
    setup = experiment.paper_setup(samples=60)
    a = loop.run_method(setup, 'test_central').e_fine
    b = loop.run_method(setup, 'sampled').e_fine
    np.testing.assert_array_equal(a, b)


def test_methods_table():
    assert methods.NAMES == ('feedback', 'sampled', 'sampled_half', 'bd',
                             'mr', 'ptc')
    assert not methods.method('feedback').feedforward
    assert methods.method('sampled_half').shift == 0.5
    assert methods.method('sampled_half').differentiator == 'sampled'
    with pytest.raises(ConfigurationError, match='method must be one of'):
        methods.method('nope')
    with pytest.raises(ConfigurationError, match='differentiator'):
        methods.Method('x', 'x', 'not-registered')


def test_preview_and_superframe_from_the_registry():
    s = ffm.FeedforwardStream(1, TS, [0.0, 1.0, 1.0])
    assert (s.preview, s.superframe, s.width) == (4, 4, 4)
    s = ffm.FeedforwardStream(1, TS, [0.0, 1.0, 1.0, 1.0], (1, 2, 3, 4))
    assert s.superframe == 12
    s = ffm.FeedforwardStream(1, TS, [0.0, 1.0, 1.0], differentiator='bd')
    assert (s.preview, s.superframe) == (2, 1)


def _indexed(**kw):
    theta = np.array([[0.01, 4e-4, 3.5e-9], [0.02, 8e-4, 7e-9]])
    return ffm.IndexedFeedforward(2, TS, theta, **kw), theta


def test_indexed_stream_overlaps_equal_the_plain_stream():
    x = reference(60)
    ff, theta = _indexed()
    plain = ffm.FeedforwardStream(2, TS, theta)
    want = {}
    for k in range(60):
        first, vals = plain.push(x[k])
        for c in range(vals.shape[1]):
            want[first + c] = vals[:, c].copy()
    got = {}
    # Preview windows of 9 samples, one new sample each: overlaps of 8.
    for k in range(52):
        emitted, restart = ff.push(100 + k, x[k:k + 9])
        assert restart is None
        for kk, u in emitted:
            assert kk - 100 not in got
            got[kk - 100] = u
    assert sorted(got) == list(range(len(got)))
    for k, u in got.items():
        np.testing.assert_array_equal(u, want[k])


def test_indexed_stream_gap_and_changed_reference_restart():
    x = reference(40)
    ff, _ = _indexed()
    ff.push(0, x[:10])
    emitted, restart = ff.push(15, x[15:20])
    assert restart == 'gap' and ff.start == 15 and ff.restarts == 1
    ff.push(20, x[20:25])
    _, restart = ff.push(22, x[22:26])       # overlap, same values
    assert restart is None and ff.stream.received == 11
    _, restart = ff.push(24, 2 * x[24:30])   # overlap, other values
    assert restart == 'changed' and ff.start == 24 and ff.restarts == 2
    assert ff.stream.received == 6


def test_indexed_stream_theta_at_frame_boundary():
    x = reference(40)
    ff, theta = _indexed()
    ff.push(0, x[:3])
    ff.set_theta(2 * theta)
    with pytest.raises(ValueError):
        ff.set_theta([1.0])
    np.testing.assert_array_equal(ff.theta, 2 * theta)
    emitted, _ = ff.push(3, x[3:20])
    ks = [k for k, _ in emitted]
    assert ks[0] == 0
