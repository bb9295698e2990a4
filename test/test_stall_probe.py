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

"""bench/stall_probe.py: the wake-up probe the real-time benchmark runs."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', 'bench'))
import stall_probe  # noqa: E402


def test_near_counts_events_that_follow_a_stall():
    """A report counts when a long enough stall came up to 2 s before."""
    stalls = [dict(t=10.0, cpu=0, late_ms=6.0),
              dict(t=20.0, cpu=1, late_ms=1.2)]
    # 10.5 and 11.4 follow the 6 ms stall; 11.6 is too late; 9.95 came
    # before it; 20.5 follows a stall too short.
    events = [10.5, 11.4, 11.6, 9.95, 20.5]
    assert stall_probe.near(events, stalls, min_ms=2.5) == 2
    assert stall_probe.near(events, stalls, min_ms=1.0) == 3
    assert stall_probe.near([], stalls) == 0


def test_probe_reports_every_cpu():
    """A short probe run: one result per CPU, every wake-up counted."""
    res = stall_probe.StallProbe(0.2, period=2e-3).start().join()
    assert sorted(res) == sorted(os.sched_getaffinity(0))
    for cpu, r in res.items():
        assert r['cpu'] == cpu and r['wakeups'] > 0
        assert r['max_ms'] >= 0.0
        assert set(r['over_ms']) == {'0.5', '1', '2', '4', '8'}
        assert all(s['late_ms'] > 1.0 for s in r['stalls'])
        assert r['stalls_not_kept'] == 0
