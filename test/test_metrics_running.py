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

"""RunningSummary: the summarize dict, one period at a time."""

import math

from ff_snap_ros.core import experiment, loop, metrics
import numpy as np
import pytest

REL = 1e-12


def assert_same(got, want, rel=REL):
    """Equal dicts of floats (nan equal to nan), to ``rel``."""
    assert list(got) == list(want)
    assert len(got['joints']) == len(want['joints'])
    for g, w in zip(got['joints'] + [got['all']],
                    want['joints'] + [want['all']]):
        assert list(g) == list(w)
        for key in w:
            assert isinstance(g[key], float), key
            if math.isnan(w[key]):
                assert math.isnan(g[key]), key
            else:
                assert g[key] == pytest.approx(w[key], rel=rel, abs=0), key


def feed(e, n, labels=None, v=None, a=None, **kw):
    rs = metrics.RunningSummary(n, **kw)
    for k in range(e.shape[1] // n):
        sl = slice(k * n, (k + 1) * n)
        rs.update(e[:, sl],
                  None if labels is None else labels[:, sl],
                  None if v is None else v[:, sl],
                  None if a is None else a[:, sl])
    return rs


@pytest.mark.parametrize('j, n', [(1, 20), (6, 20), (3, 1), (2, 2)])
def test_random_data_equals_summarize(j, n):
    rng = np.random.default_rng(j * 100 + n)
    k = 300
    e = rng.standard_normal((j, k * n)) * 10.0 ** rng.uniform(-6, 0, (j, 1))
    labels = rng.integers(0, 3, (j, k * n)).astype(np.int8)
    labels[0, :] = np.where(labels[0] == 2, 1, labels[0])  # a phase unused
    t = np.arange(k * n) * 5e-3 / n
    for lab in (None, labels):
        want = metrics.summarize(t, e, n, lab)
        assert_same(feed(e, n, lab).result(), want)


@pytest.fixture(scope='module')
def real_run():
    setup = experiment.paper_setup(n_joints=2, move=dict(repeat=2))
    return loop.run_method(setup, 'mr')


def test_real_run_equals_summarize(real_run):
    r = real_run
    want = r.summary()
    # Labels from the run, as the logger's whole-run classification.
    assert_same(feed(r.e_fine, r.substeps, r.labels()).result(), want)
    # Classified here, with the run's largest |r'|, |r''| as scales.
    scales = (np.abs(r.v_fine).max(), np.abs(r.a_fine).max())
    got = feed(r.e_fine, r.substeps, v=r.v_fine, a=r.a_fine,
               scales=scales).result()
    assert_same(got, want)


def test_running_scales_match_on_a_real_run(real_run):
    # The real reference starts at rest (exact zeros): the running maxima
    # classify exactly as the whole run does.
    r = real_run
    got = feed(r.e_fine, r.substeps, v=r.v_fine, a=r.a_fine).result()
    assert_same(got, r.summary())


def test_several_periods_per_update(real_run):
    r = real_run
    n = r.substeps
    rs = metrics.RunningSummary(n)
    lab = r.labels()
    for k0 in range(0, r.e_fine.shape[1], 7 * n):
        sl = slice(k0, k0 + 7 * n)
        rs.update(r.e_fine[:, sl], lab[:, sl])
    assert rs.periods == r.e_fine.shape[1] // n
    assert_same(rs.result(), r.summary())


def test_long_runs_stay_accurate():
    # One large period, then many small ones: plain accumulation drops
    # the small contributions (1e-9 relative each) entirely.
    n = 4
    rs = metrics.RunningSummary(n)
    big = np.full((1, n), 1.0)
    small = np.full((1, n), 1e-9 * 2 ** -0.5)
    rs.update(big)
    block = np.tile(small, (1, 1000))
    periods = 20000
    for _ in range(periods // 1000):
        rs.update(block)
    exact_sq = math.fsum([n * 1.0] + [n * 0.5e-18] * periods)
    want = math.sqrt(exact_sq / ((periods + 1) * n))
    naive = n * 1.0
    for _ in range(periods):
        naive += n * 0.5e-18
    assert naive == n * 1.0          # the plain sum lost everything
    got = rs.result()['joints'][0]['rms']
    assert got == pytest.approx(want, rel=1e-15)


def test_non_finite_is_refused_and_harmless():
    rs = metrics.RunningSummary(2)
    rs.update([[1.0, 2.0]], [[0, 1]])
    before = rs.result()
    for bad in ([[np.nan, 0.0]], [[np.inf, 0.0]]):
        with pytest.raises(ValueError):
            rs.update(bad, [[0, 0]])
    with pytest.raises(ValueError):
        rs.update([[1.0, 1.0]], velocity=[[np.nan, 0]],
                  acceleration=[[0, 0]])
    with pytest.raises(ValueError):
        rs.update([[1.0, 1.0]], [[0, 3]])           # no such phase
    with pytest.raises(ValueError):
        rs.update([[1.0, 1.0]])                     # phases missing
    with pytest.raises(ValueError):
        rs.update([[1.0, 1.0, 1.0]], [[0, 0, 0]])   # not whole periods
    with pytest.raises(ValueError):
        rs.update([[1.0, 1.0], [1.0, 1.0]], [[0, 0]] * 2)  # joints
    assert rs.periods == 1
    assert_same(rs.result(), before, rel=0)


def test_empty_summary():
    got = metrics.RunningSummary(20).result()
    assert got['joints'] == []
    assert all(math.isnan(x) for x in got['all'].values())


@pytest.mark.parametrize('capacity', [4, 6, 20000])
def test_an_envelope_takes_blocks_as_it_takes_periods(capacity):
    """add_periods(m periods) leaves the envelope that m add() calls do."""
    rng = np.random.default_rng(capacity)
    one = metrics.Envelope(2, capacity)
    many = metrics.Envelope(2, capacity)
    k = 0
    for m in [1, 8, 3, 8, 8, 1, 2, 8, 5, 8, 8, 8, 7]:
        e = rng.standard_normal((2, m, 20))
        t0 = (k + np.arange(m)) * 0.005
        ph = rng.integers(0, 3, m).astype(np.int8)
        for p in range(m):
            one.add(t0[p], t0[p] + 0.004, e[:, p], int(ph[p]))
        many.add_periods(t0, t0 + 0.004, e, ph)
        k += m
        for a, b in zip(one.curves(), many.curves()):
            np.testing.assert_array_equal(a, b)
        assert (one.size, one.span, one._open) == \
            (many.size, many.span, many._open)
    with pytest.raises(ValueError):
        many.add_periods([0.0], [0.004], np.full((2, 1, 20), np.nan), [2])
