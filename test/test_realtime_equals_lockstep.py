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
A real-time run with no late command is the lockstep run with the same D.

With synchronous actuation u[k] acts on exactly ``[k Ts + D, (k+1) Ts +
D)`` whenever it arrives in time, so the real-time loop of processes on
the wall clock applies the same input sequence to the same exact plant as
the offline loop with ``Setup.actuation_delay = D``: every metric of the
logger's run equals the offline one to 1e-9.  A run in which a command was
late (a loaded machine can stall a process past D), or whose feedback
went without its u_ff or r (their writers stalled past the preview), is
not such a run; it is run again, up to three times, and the faults the
nodes counted are kept in the failure message.
"""

import glob
import json
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from ff_snap_ros import bringup
from ff_snap_ros.core import experiment, loop
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The real-time default, a whole period: a command is late only if the
#: loop misses its sample.
DELAY = experiment.realtime_delay()


def realtime_run(setup, domain_id, out):
    """Run the loop once: the logger's summary, counters, those before."""
    cfgs = bringup.node_configs(setup, 'mr', output_dir=out, realtime=True,
                                thread_priority=bringup.PRIORITIES)
    b = bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                        workdir=os.path.join(out, 'w'))
    reports = {}

    def on_report(msg):
        for st in msg.status:
            reports[st.hardware_id] = {kv.key: kv.value for kv in st.values}

    def written():
        """Return the runs written since the reset that hold the whole move."""
        out_files = []
        for f in glob.glob(os.path.join(out, 'mr*.json')):
            if os.path.getmtime(f) < t0:
                continue
            with open(f) as fh:
                if json.load(fh).get('samples') == setup.samples:
                    out_files.append(f)
        return out_files
    with b:
        b.watcher.create_subscription(DiagnosticArray, '/diagnostics',
                                      on_report, 10)
        b.wait_for_graph(60)
        # The counters so far (start-up) are not the run's: the last
        # reports before the reset are subtracted (their faults and those
        # until the reset count against the run).
        b.spin_until(lambda: all(n in reports for n in FAULTS), 10.0)
        before = {n: dict(r) for n, r in reports.items()}
        t0 = time.time()
        b.reset(timeout=30.0)
        assert b.spin_until(lambda: written(), 60.0), 'no run was written'
        # The plant's counters once a report covers the whole run (they
        # come once a second).
        b.spin_until(lambda: int(float(reports.get(
            '/plant_simulator_node', {}).get('commands_on_time', 0)))
            >= setup.samples, 10.0)
    with open(max(written(), key=os.path.getmtime)) as f:
        logged = json.load(f)
    return logged, reports, before


#: What makes a run other than lockstep's, per node: a command that acted
#: late, a sample the plant skipped, and a sample that feedback_node served
#: without its u_ff or r (its writer stalled past the preview), dropped or
#: found stale.
FAULTS = {'/plant_simulator_node': ('commands_late', 'samples_missed'),
          '/feedback_node': ('late_feedforward', 'late_reference',
                             'dropped', 'stale')}


def faults(reports, before):
    """Return the timing faults counted since ``before`` (-1: none said)."""
    def count(r, node, key):
        return int(float(r.get(node, {}).get(key, -1)))
    return {key: count(reports, node, key) - max(0, count(before, node, key))
            for node, keys in FAULTS.items() for key in keys}


def test_a_realtime_run_without_late_commands_equals_lockstep(domain_id,
                                                              tmp_path):
    setup = experiment.paper_setup(actuation_delay=DELAY)
    want = loop.run_method(setup, 'mr').summary()
    tried = []
    for attempt in range(3):
        logged, reports, before = realtime_run(
            setup, domain_id, str(tmp_path / ('run%d' % attempt)))
        plant = reports.get('/plant_simulator_node', {})
        found = faults(reports, before)
        tried.append((found, logged.get('samples')))
        if int(float(plant.get('commands_on_time', 0))) >= setup.samples \
                and not any(found.values()):
            break
    else:
        pytest.fail('no real-time run without a timing fault in 3 tries '
                    '(faults, samples): %s' % tried)
    assert logged['samples'] == setup.samples
    for key, value in want['all'].items():
        assert abs(logged['all'][key] - value) <= 1e-9 * abs(value), (
            key, logged['all'], want['all'], reports)
