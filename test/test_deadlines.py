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

"""The deadline accounting of core, directly: no ROS."""

import math

from ff_snap_ros.core.deadlines import DeadlineMonitor, ERROR, OK, WARN
import numpy as np
import pytest

TS = 5e-3


def test_window_statistics_are_those_of_the_last_window_samples():
    rng = np.random.default_rng(1)
    lat = rng.exponential(2e-4, 2500)
    mon = DeadlineMonitor(TS, window=1000)
    for x in lat:
        mon.record(x)
    np.testing.assert_array_equal(mon.recent(), lat[-1000:])
    s = mon.stats()
    p50, p99 = np.percentile(lat[-1000:], [50, 99])
    assert s['window'] == 1000 and s['samples'] == 2500
    assert s['lateness_p50_ms'] == pytest.approx(1e3 * p50, rel=1e-12)
    assert s['lateness_p99_ms'] == pytest.approx(1e3 * p99, rel=1e-12)
    assert s['lateness_max_ms'] == pytest.approx(1e3 * lat[-1000:].max())
    assert s['lateness_max_total_ms'] == pytest.approx(1e3 * lat.max())


def test_the_count_over_warn_covers_the_whole_run_not_the_window():
    """A burst early in the run leaves the window; the count keeps it."""
    mon = DeadlineMonitor(TS, window=100)           # warn: Ts/5 = 1 ms
    for _ in range(30):
        mon.record(2e-3)                             # late, not missed
    for _ in range(500):
        mon.record(1e-4)
    mon.record(1e-3)                                 # at warn: not over
    s = mon.stats()
    assert s['late_over_warn'] == 30 and s['warn_ms'] == pytest.approx(1.0)
    assert s['lateness_p99_ms'] < 1.0                # the window forgot
    assert s['missed'] == 0
    assert '30 later than 1.000 ms' in mon.summary()


def test_misses_lateness_beyond_a_period_and_the_report_levels():
    mon = DeadlineMonitor(TS, window=100)
    assert mon.report()[0] == OK                     # nothing yet
    for _ in range(100):
        mon.record(1e-4)
    assert mon.report()[:2] == (OK, 'on time')
    for _ in range(5):
        mon.record(1.5e-3)                           # p99 over Ts/5
    level, message, _ = mon.report()
    assert level == WARN and message.startswith('p99 lateness')
    mon.record(6e-3)                                 # beyond a period
    mon.miss(3)                                      # never served
    mon.miss(0)
    level, message, s = mon.report()
    assert (level, message) == (ERROR, '4 samples missed')
    assert s['missed'] == 4 and s['missed_since_last_report'] == 4
    assert mon.report()[2]['missed_since_last_report'] == 0


def test_non_finite_lateness_is_refused_and_changes_nothing():
    mon = DeadlineMonitor(TS)
    mon.record(1e-4)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match='finite'):
            mon.record(bad)
    s = mon.stats()
    assert s['samples'] == 1 and s['lateness_max_total_ms'] == \
        pytest.approx(0.1)


def test_reset_forgets_and_memory_is_the_ring_alone():
    mon = DeadlineMonitor(TS, window=50)
    ring = mon._ring
    for i in range(10_000):
        mon.record(2e-3 if i % 7 == 0 else 1e-4)
    assert mon._ring is ring and ring.size == 50     # constant memory
    mon.reset()
    s = mon.stats()
    assert (s['samples'], s['missed'], s['late_over_warn'], s['window']) \
        == (0, 0, 0, 0)
    assert math.isnan(s['lateness_p99_ms'])


@pytest.mark.parametrize('kw,reason', [
    (dict(period=0.0), 'period'), (dict(period=TS, error=0.0), 'error'),
    (dict(period=TS, warn=-1.0), 'warn')])
def test_bad_settings_are_refused(kw, reason):
    with pytest.raises((ValueError, TypeError), match=reason):
        DeadlineMonitor(**kw)
