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
SIGKILL one node of a running multi-process lockstep loop, start it again.

The loop resumes without a manual reset, and nothing acts on a sample from
before the restart: the commands the plant receives (as feedback_node
stamps them) never go back in time or repeat, and after a plant restart
the new run, recorded by the logger as a run of its own, equals the
offline loop to 1e-9.
"""

import json
import os
import time

from ff_snap_ros import bringup
from ff_snap_ros.recording import records
from ff_snap_ros.core import experiment
from ff_snap_ros.core import loop
from ff_snap_ros.nodes.common import DATA_QOS
import numpy as np
import pytest
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SAMPLES = 500
KILL_AT = 150


class Monitor(Node):
    """Records every stamped command: (epoch, k) in arrival order."""

    def __init__(self, context):
        super().__init__('restart_monitor', context=context)
        self.commands = []
        self.create_subscription(JointTrajectory, 'effort_command_block',
                                 self._on_u, DATA_QOS)

    def _on_u(self, msg):
        k = (msg.header.stamp.sec * 1_000_000_000
             + msg.header.stamp.nanosec) // 5_000_000
        self.commands += [(msg.header.frame_id, k + p)
                          for p in range(len(msg.points))]


def no_command_goes_back(commands):
    """Within each epoch, commands move strictly forward."""
    last = {}
    for epoch, k in commands:
        assert k > last.get(epoch, -1), (epoch, k, last.get(epoch))
        last[epoch] = k


@pytest.mark.parametrize('victim', ['feedback_node', 'feedforward_node',
                                    'trajectory_node',
                                    'plant_simulator_node'])
def test_kill_and_restart_a_node_mid_run(victim, domain_id, tmp_path):
    setup = experiment.paper_setup(move=dict(repeat=3), samples=SAMPLES)
    # A killed node's last sample is lost for good: the lockstep plant
    # (or feedback_node) gives it up after the wait limit, not 60 s.
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path),
                                timeout=1.0, wait_limit=2.0)
    with bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                         workdir=str(tmp_path / 'work')) as b:
        mon = Monitor(b.context)
        b.executor.add_node(mon)
        b.wait_for_graph(timeout=60.0)
        b.reset()
        start = b.watcher.periods
        b.call('/plant_simulator_node/start')
        assert b.spin_until(lambda: b.watcher.periods - start >= KILL_AT,
                            60.0)
        t0 = time.time()
        b.kill(victim)
        b.spin_until(lambda: False, 1.5)
        extra = ()
        if victim == 'plant_simulator_node':
            # A new run, by itself, once the loop's three readers and
            # the bringup's have matched the new process.
            extra = ('-p', 'autostart:=true', '-p', 'autostart_readers:=4')
        b.restart(victim, extra)
        if victim == 'plant_simulator_node':
            # The restarted plant runs SAMPLES anew; every node follows,
            # and the logger closes the new run at its last period.
            path = os.path.join(str(tmp_path), 'mr-1.json')
            b.wait_for_file(path, t0, timeout=120.0)
        else:
            assert b.spin_until(
                lambda: b.watcher.periods - start >= SAMPLES, 120.0), \
                'the loop did not resume'
        b.check_processes()
    no_command_goes_back(mon.commands)
    epochs = [e for e, _ in mon.commands]
    if victim == 'plant_simulator_node':
        assert len(set(epochs)) == 2
        first_new = [k for e, k in mon.commands if e == epochs[-1]][0]
        assert first_new == 0                  # the new run from its start
        rec = records.load_run(os.path.join(str(tmp_path), 'mr-1.npz'))
        ref = loop.run_method(setup, 'mr')
        # Every period the logger recorded equals the offline run's (on a
        # loaded machine a lockstep logger can fall behind by more than
        # the writers' history: those periods are missing and counted).
        n = setup.substeps
        k = np.asarray(rec['k'])
        assert rec['first_index'] == 0 and len(k) > SAMPLES // 2
        got = rec['e_fine'].reshape(1, len(k), n)
        want = ref.e_fine.reshape(1, SAMPLES, n)[:, k, :]
        assert np.abs(got - want).max() <= 1e-9 * np.abs(ref.e_fine).max()
        summary = json.load(open(os.path.join(str(tmp_path), 'mr-1.json')))
        assert summary['gaps'] == (k[-1] - k[0] + 1) - len(k)
        # The killed run was closed with what it had: the gap is between
        # the two runs' files.
        assert os.path.exists(os.path.join(str(tmp_path), 'mr.json'))
    else:
        assert len(set(epochs)) == 1


@pytest.mark.parametrize('victim', ['feedback_node', 'feedforward_node'])
def test_kill_and_restart_in_real_time(victim, domain_id, tmp_path):
    """
    Real time: while a node is down the loop falls back, then resumes.

    Killed feedback: the plant holds its last input; killed feedforward:
    feedback runs without u_ff (both counted).  The restarted node acts
    only on live samples: its commands (or u_ff) start after the kill and
    never go back in time.
    """
    setup = experiment.paper_setup(move=dict(repeat=30),
                                   actuation_delay=experiment.realtime_delay())
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path),
                                realtime=True)
    with bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                         workdir=str(tmp_path / 'work')) as b:
        mon = Monitor(b.context)
        b.executor.add_node(mon)
        b.wait_for_graph(timeout=60.0)
        b.call('/plant_simulator_node/reset')
        b.reset()
        assert b.spin_until(lambda: len(mon.commands) > 200, 30.0)
        b.kill(victim)
        b.spin_until(lambda: False, 1.0)
        at_kill = max(k for _, k in mon.commands)
        n = len(mon.commands)
        b.restart(victim)
        assert b.spin_until(lambda: len(mon.commands) > n + 200, 60.0), \
            'the loop did not resume'
        b.check_processes()
    no_command_goes_back(mon.commands)
    if victim == 'feedback_node':
        # The new process's first command is for a live sample.
        first = mon.commands[n][1]
        assert first > at_kill + 100          # a second (and more) later
