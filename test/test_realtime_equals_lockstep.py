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
late (a loaded machine can stall a process past D) is not such a run; it
is run again, up to three times, and the count of late commands is kept
in the failure message.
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
    """Run the real-time loop once; return the logger's summary, counters."""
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
    return logged, reports.get('/plant_simulator_node', {})


def test_a_realtime_run_without_late_commands_equals_lockstep(domain_id,
                                                              tmp_path):
    setup = experiment.paper_setup(actuation_delay=DELAY)
    want = loop.run_method(setup, 'mr').summary()
    tried = []
    for attempt in range(3):
        logged, plant = realtime_run(setup, domain_id,
                                     str(tmp_path / ('run%d' % attempt)))
        late = int(float(plant.get('commands_late', -1)))
        missed = int(float(plant.get('samples_missed', -1)))
        tried.append((late, missed, logged.get('samples')))
        if late == 0 and missed == 0:
            break
    else:
        pytest.fail('no real-time run without late commands in 3 tries '
                    '(late, missed, samples): %s' % tried)
    assert logged['samples'] == setup.samples
    for key, value in want['all'].items():
        assert abs(logged['all'][key] - value) <= 1e-9 * abs(value), key
    assert int(float(plant['commands_on_time'])) >= setup.samples
