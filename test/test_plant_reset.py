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
A reset of the plant mid-run restarts the whole loop (issue 10).

``~/reset`` (and ``~/start``) of plant_simulator_node returns the plant to
its initial state and begins a new epoch on its outputs.  The rest of the
loop restarts on it as when the plant process restarts: trajectory_node
its reference, feedback_node K, feedforward_node its stream, the logger a
new run.  With the old epoch kept, K (integrator and filters) and the
buffered inputs acted on a plant that had jumped, until each node's own
reset came, if ever.  Over real DDS, no other node is reset here.
"""

import math
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from ff_snap_ros import bringup
from ff_snap_ros import interfaces as itf
from ff_snap_ros import records
from ff_snap_ros.core import experiment
from ff_snap_ros.core import loop
from ff_snap_ros.nodes.common import DATA_QOS
import numpy as np
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TS_NS = 5_000_000
RESET_AT = 205            # lockstep: r is mid-move there (0.04, 0.5/s)


class Monitor(Node):
    """Records y[k], r[k] and u[k] with their epochs, and /diagnostics."""

    def __init__(self, context):
        super().__init__('reset_monitor', context=context)
        self.y = []               # (epoch, k, y) in arrival order
        self.u = []               # (epoch, k, u)
        self.r = {}               # epoch -> {k: r}, the latest of each k
        self.first_r = {}         # epoch -> (k0, r[k0]) of its first message
        self.diag = {}            # node -> {key: value}
        self.create_subscription(JointState, 'joint_states', self._on_y,
                                 DATA_QOS)
        self.create_subscription(JointState, 'effort_command_stamped',
                                 self._on_u, DATA_QOS)
        self.create_subscription(JointTrajectory, 'reference', self._on_r,
                                 DATA_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 self._on_diag, 50)

    def _on_y(self, msg):
        k, y = itf.unpack_joint_values(msg, ['joint1'], TS_NS)
        self.y.append((itf.epoch_of(msg), k, float(y[0])))

    def _on_u(self, msg):
        k, u = itf.unpack_joint_values(msg, ['joint1'], TS_NS, 'effort')
        self.u.append((itf.epoch_of(msg), k, float(u[0])))

    def _on_r(self, msg):
        k0, states = itf.unpack_reference(msg, ['joint1'], TS_NS)
        epoch = itf.epoch_of(msg)
        self.first_r.setdefault(epoch, (k0, float(states[0, 0, 0])))
        got = self.r.setdefault(epoch, {})
        for p in range(states.shape[0]):
            got[k0 + p] = float(states[p, 0, 0])

    def _on_diag(self, msg):
        for st in msg.status:
            self.diag[st.hardware_id] = {kv.key: kv.value
                                         for kv in st.values}

    def count(self, node, key):
        """Return a node's last reported counter (0 if none yet)."""
        return int(float(self.diag.get('/' + node, {}).get(key, 0)))


def commands_move_forward(commands):
    """Within each epoch, the commands' samples strictly increase."""
    last = {}
    for epoch, k, _ in commands:
        assert k > last.get(epoch, -1), (epoch, k, last.get(epoch))
        last[epoch] = k


def test_lockstep_plant_reset_mid_move_restarts_the_loop(domain_id,
                                                         tmp_path):
    """
    Lockstep: after ~/reset and ~/start of the plant alone, mid-move.

    The new run, recorded by the logger as a run of its own, equals the
    offline loop from rest to 1e-9: K, the reference and the feedforward
    all restarted with the plant, none on the old run's state.
    """
    setup = experiment.paper_setup(move=dict(repeat=3))
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path),
                                timeout=2.0)
    with bringup.Bringup(cfgs, domain_id=domain_id,
                         workdir=str(tmp_path / 'w')) as b:
        mon = Monitor(b.context)
        b.executor.add_node(mon)
        b.wait_for_graph(timeout=60.0)
        b.reset()
        b.call('/plant_simulator_node/start')
        assert b.spin_until(lambda: b.watcher.periods >= RESET_AT, 60.0)
        t0 = time.time()
        b.call('/plant_simulator_node/reset')
        b.call('/plant_simulator_node/start')
        b.wait_for_file(os.path.join(str(tmp_path), 'mr-1.json'), t0,
                        timeout=120.0)
        nodes = b.nodes
        assert nodes['feedback_node'].epoch_changes['measurement'] == 1
        assert nodes['trajectory_node'].epoch_changes['measurement'] == 1
        assert nodes['feedforward_node'].epoch_changes['reference'] == 1
        assert nodes['logger_node'].epoch_changes['plant'] == 1
        assert nodes['plant_simulator_node'].runs == 3   # start, reset, start
    commands_move_forward(mon.u)
    epochs = list(dict.fromkeys(e for e, _, _ in mon.u))
    assert len(epochs) == 2
    # The old run was stopped mid-move, well away from the start.
    k_stop = max(k for e, k, _ in mon.u if e == epochs[0])
    assert abs(mon.r[epochs[0]][k_stop]) > 0.02
    # The new run's reference starts at the start, where the plant is.
    k0, r0 = mon.first_r[epochs[1]]
    assert k0 >= k_stop and r0 == 0.0
    rec = records.load_run(os.path.join(str(tmp_path), 'mr-1.npz'))
    ref = loop.run_method(setup, 'mr')
    n = setup.substeps
    k = np.asarray(rec['k'])                   # relative to first_index
    assert rec['first_index'] == k0 and len(k) > setup.samples // 2
    got = rec['e_fine'].reshape(1, len(k), n)
    want = ref.e_fine.reshape(1, setup.samples, n)[:, k, :]
    assert np.abs(got - want).max() <= 1e-9 * np.abs(ref.e_fine).max()


def test_realtime_plant_reset_mid_move_keeps_the_loop_bounded(domain_id,
                                                              tmp_path):
    """
    Real time, as processes: the plant alone is reset while far from start.

    Every node follows its new epoch (counted on /diagnostics): feedback
    resets K, trajectory_node restarts the reference from the start (the
    plant's initial position), feedforward_node its stream and the logger
    starts a new run.  After the reset the error stays at the real-time
    loop's usual size, far below the 0.05 the plant jumped, and it does not
    grow; no command is clamped.
    """
    setup = experiment.paper_setup(move=dict(repeat=30))
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path),
                                realtime=True)
    for cfg in cfgs:
        if cfg.exe == 'logger_node':
            # No plots: drawing one takes a core for a second on this
            # 2-core machine, and a starved node lags the loop.
            cfg.params['plot'] = False
    b = bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                        workdir=str(tmp_path / 'w'))
    watched = (('feedback_node', 'epoch_changes.measurement'),
               ('trajectory_node', 'epoch_changes.measurement'),
               ('feedforward_node', 'epoch_changes.reference'),
               ('logger_node', 'epoch_changes.plant'))
    with b:
        mon = Monitor(b.context)
        b.executor.add_node(mon)
        b.wait_for_graph(timeout=60.0)
        b.reset()
        b.spin_until(lambda: False, 2.5)
        before = {w: mon.count(*w) for w in watched}
        # b.reset reset the plant last: a new run.  (Whether a node counts
        # that as a change depends on whether an old-run sample reached it
        # in between: CI saw feedback at 0 once; the reset below is what
        # the test is about, counted as a difference.)
        assert mon.count('plant_simulator_node', 'runs') >= 1
        old = mon.y[-1][0]
        # Far out on the move (0.05 from the start), then the reset.
        assert b.spin_until(lambda: mon.y[-1][2] > 0.045, 10.0)
        y_at_reset = mon.y[-1][2]
        b.call('/plant_simulator_node/reset')
        b.spin_until(lambda: False, 3.0)
        b.check_processes()
        # Every node reports its epoch change within a second or two.
        assert b.spin_until(lambda: all(
            mon.count(*w) == before[w] + 1 for w in watched), 5.0), (
                before, {w: mon.count(*w) for w in watched})
        clamped = mon.count('feedback_node', 'clamped')
    assert y_at_reset > 0.045
    new = mon.y[-1][0]
    assert new != old
    ys = [(k, y) for e, k, y in mon.y if e == new]
    assert abs(ys[0][1]) < 1e-12                 # back at the start
    # The reference of the new run starts there too.
    _, r0 = mon.first_r[new]
    assert r0 == 0.0
    commands_move_forward(mon.u)
    # e[k] = r[k] - y[k] over the new run (at least 2.5 s of samples).
    r = mon.r[new]
    e = np.array([r[k] - y for k, y in ys if k in r])
    assert len(e) > 400, len(e)
    # The real-time loop's error is about 1e-3 (the commands act ~3 ms
    # late, docs/benchmarks.md); the plant jumped by 0.05, which the old
    # reference and K would have seen as an error.
    assert np.abs(e).max() < 0.02, np.abs(e).max()
    # No growth: the second half of the new run is no worse than the first.
    half = len(e) // 2
    rms = [math.sqrt(np.mean(part ** 2)) for part in (e[:half], e[half:])]
    assert rms[1] < 5e-3 and rms[1] < 3 * rms[0] + 1e-3, rms
    # u stays at the move's size: m a = 0.008 N at the peak (measured
    # about 0.01); K's answer to the 0.05 jump would be about 0.09.
    u = np.array([v for ep, _, v in mon.u if ep == new])
    assert np.abs(u).max() < 0.05, np.abs(u).max()
    assert clamped == 0                 # never near max_effort (1e3)
