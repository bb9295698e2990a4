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
Real time under stress: busy processes load both cores, and the plant stalls.

The loop runs on the wall clock as processes.  Two busy processes load
both cores for 8 s; in the middle of it the plant process is stopped
(SIGSTOP) for 0.3 s, as a host that stalls would stop it.  The load alone
does not always make the plant miss a sample under the normal scheduler (a
clean-clone CI run once got through it without one), the stall always
does: 60 samples.  An independent subscriber counts the measurements y[k]
that never came; the plant's own ``/diagnostics`` must count at least as
many missed samples, no node may die, the measurements must keep coming
after the stress, and every node stops with exit 0.
"""

import multiprocessing
import os
import re
import signal
import time

from ff_snap_ros import bringup
from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import experiment
from ff_snap_ros.nodes.common import DATA_QOS
import pytest
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.slow]
STRESS_S = 8.0
STALL_S = 0.3


def _busy(seconds):
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:       # bounded: stops by itself
        x += 1


def test_stress_is_counted_and_the_loop_recovers(domain_id, tmp_path):
    setup = experiment.paper_setup(move=dict(repeat=30),
                                   actuation_delay=experiment.realtime_delay())
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path),
                                realtime=True)
    b = bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                        workdir=str(tmp_path / 'w'))
    seen = []
    reports = {}
    from diagnostic_msgs.msg import DiagnosticArray
    with b:
        b.watcher.create_subscription(
            JointState, 'joint_states',
            lambda m: seen.append((itf.epoch_of(m), itf.index_of(
                itf.stamp_ns(m.header.stamp), 5_000_000))), DATA_QOS)
        b.watcher.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: reports.update({s.hardware_id: {
                kv.key: kv.value for kv in s.values} for s in m.status}),
            10)
        b.wait_for_graph(60)
        b.call('/plant_simulator_node/reset')
        b.reset()
        b.spin_until(lambda: False, 2.0)
        k0 = len(seen)
        workers = [multiprocessing.Process(target=_busy, args=(STRESS_S,))
                   for _ in range(os.cpu_count() or 2)]
        for w in workers:
            w.start()
        b.spin_until(lambda: False, STRESS_S / 2)
        plant = b.procs['plant_simulator_node'][0]
        os.kill(plant.pid, signal.SIGSTOP)
        try:
            time.sleep(STALL_S)
        finally:
            os.kill(plant.pid, signal.SIGCONT)
        b.spin_until(lambda: False, STRESS_S / 2 - STALL_S)
        for w in workers:
            w.join()
        n_after = len(seen)
        # After the stress the measurements keep coming: 300 of them (1.5 s
        # at 200 Hz; waited for, a slow machine takes longer to catch up).
        again = b.spin_until(lambda: len(seen) - n_after > 300, 30.0)
        b.check_processes()                   # nobody died
        assert again, len(seen) - n_after
        assert len(seen) > k0
        b.spin_until(lambda: '/plant_simulator_node' in reports and int(
            float(reports['/plant_simulator_node']['missed'])) >= STALL_S
            / 5e-3 - 2, 30.0)
        assert int(float(reports['/plant_simulator_node']['missed'])) >= \
            STALL_S / 5e-3 - 2, reports['/plant_simulator_node']
    # This run's plant only (its epoch: the last message's).  A clean-clone
    # CI run once saw a sample index near 0 among this run's (about 3.6e11
    # on the wall clock): most likely a lockstep writer of an earlier test
    # on a reused domain id; not found yet.
    ours = seen[-1][0]
    ks = sorted(set(k for epoch, k in seen if epoch == ours))
    gaps = sum(b - a - 1 for a, b in zip(ks, ks[1:]) if b > a + 1)
    # What the plant says it missed (its summary line at the stop, which
    # covers the whole run) includes every sample a subscriber never got.
    log = open(os.path.join(b.workdir, 'plant_simulator_node.log')).read()
    missed = int(re.search(r'(\d+) samples, (\d+) missed', log).group(2))
    assert missed >= gaps, (missed, gaps)
    for name, (proc, _) in b.procs.items():
        assert proc.returncode == 0, name
