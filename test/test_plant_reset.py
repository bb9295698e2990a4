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
A reset of the plant mid-run restarts the whole loop.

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
from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.recording import records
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
    """Records y[k], r[k], u[k] and u_ff[k] with their epochs, /diagnostics."""

    def __init__(self, context):
        super().__init__('reset_monitor', context=context)
        self.y = []               # (epoch, k, y) in arrival order
        self.u = []               # (epoch, k, u)
        self.ff = []              # (epoch, k) of u_ff
        self.rms_k = []           # k of the logger's running RMS
        self.r = {}               # epoch -> {k: r}, the latest of each k
        self.first_r = {}         # epoch -> (k0, r[k0]) of its first message
        self.diag = {}            # node -> {key: value}
        self.diag_ns = {}         # node -> stamp of its last report [ns]
        self.create_subscription(JointState, 'joint_states', self._on_y,
                                 DATA_QOS)
        self.create_subscription(JointTrajectory, 'effort_command_block',
                                 self._on_u, DATA_QOS)
        self.create_subscription(JointTrajectory, 'feedforward_block',
                                 self._on_ff, DATA_QOS)
        self.create_subscription(JointState, 'tracking_error_rms',
                                 self._on_rms, DATA_QOS)
        self.create_subscription(JointTrajectory, 'reference', self._on_r,
                                 DATA_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 self._on_diag, 50)

    def _on_y(self, msg):
        k, y = itf.unpack_joint_values(msg, ['joint1'], TS_NS)
        self.y.append((itf.epoch_of(msg), k, float(y[0])))

    def _on_u(self, msg):
        k0, u = itf.unpack_effort_block(msg, ['joint1'], TS_NS)
        self.u += [(itf.epoch_of(msg), k0 + p, float(v[0]))
                   for p, v in enumerate(u)]

    def _on_ff(self, msg):
        k0, u = itf.unpack_effort_block(msg, ['joint1'], TS_NS)
        self.ff += [(itf.epoch_of(msg), k0 + p) for p in range(len(u))]

    def _on_rms(self, msg):
        self.rms_k.append(itf.stamp_ns(msg.header.stamp) // TS_NS)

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
            self.diag_ns[st.hardware_id] = itf.stamp_ns(msg.header.stamp)

    def count(self, node, key):
        """Return a node's last reported counter (0 if none yet)."""
        return int(float(self.diag.get('/' + node, {}).get(key, 0)))


def followed(b, mon, watched, since_ns, timeout=60.0):
    """
    Wait until every node follows the plant's run begun by ``since_ns``.

    Returns that run's epoch and the watched counters once they are final
    for it.  The plant's first report stamped after ``since_ns`` (when its
    ~/reset had returned) names the run.  A node has followed once an
    output of it belongs to the run: trajectory_node's r, feedback_node's
    u and feedforward_node's u_ff carry its epoch, the logger's running
    RMS a period of it (the indices of a real-time run come after those of
    the run before).  Each node's next /diagnostics report then counts
    the change (or not); nothing is left to the timing of a loaded machine.
    """
    plant = '/plant_simulator_node'
    assert b.spin_until(lambda: mon.diag_ns.get(plant, 0) > since_ns,
                        timeout), 'no report of the plant'
    epoch = mon.diag[plant]['epoch']
    assert b.spin_until(lambda: any(e == epoch for e, _, _ in mon.y),
                        timeout), 'no measurement of the run %s' % epoch
    k1 = min(k for e, k, _ in mon.y if e == epoch)

    def all_followed():
        return (epoch in mon.r and any(e == epoch for e, _, _ in mon.u)
                and any(e == epoch for e, _ in mon.ff)
                and any(k >= k1 for k in mon.rms_k))
    assert b.spin_until(all_followed, timeout), (
        epoch in mon.r, any(e == epoch for e, _, _ in mon.u),
        any(e == epoch for e, _ in mon.ff), any(k >= k1 for k in mon.rms_k))
    now = time.time_ns()            # the nodes' ROS clock: the system's
    assert b.spin_until(lambda: all(
        mon.diag_ns.get('/' + node, 0) > now for node, _ in watched),
        timeout), 'no report after the run began'
    return epoch, {w: mon.count(*w) for w in watched}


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
    starts a new run.  After the reset the error stays far below the 0.05
    the plant jumped, and it does not grow; no command is clamped.  Every
    step waits for what it needs; only the error figures are real time.
    """
    setup = experiment.paper_setup(move=dict(repeat=30),
                                   actuation_delay=experiment.realtime_delay())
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
        t_reset = time.time_ns()        # the plant's new run has begun
        # b.reset reset the plant last: a new run.  (Whether a node counts
        # that as a change depends on whether an old-run sample reached it
        # in between: CI saw feedback at 0 once; the reset below is what
        # the test is about, counted as a difference.)
        old, before = followed(b, mon, watched, t_reset)
        assert mon.count('plant_simulator_node', 'runs') >= 1
        # Far out on the move (0.05 from the start), then the reset.
        assert b.spin_until(lambda: mon.y[-1][0] == old
                            and mon.y[-1][2] > 0.045, 60.0)
        y_at_reset = mon.y[-1][2]
        b.call('/plant_simulator_node/reset')
        t_reset = time.time_ns()
        # Every node follows the new run and counts it, once.
        new, after = followed(b, mon, watched, t_reset)
        assert all(after[w] == before[w] + 1 for w in watched), (
            before, after)

        # e[k] = r[k] - y[k] over the new run: at least 2 s of samples.
        def errors():
            r = mon.r.get(new, {})
            return np.array([r[k] - y for e, k, y in mon.y
                             if e == new and k in r])
        assert b.spin_until(lambda: len(errors()) > 400, 60.0), len(
            errors())
        b.check_processes()
        clamped = mon.count('feedback_node', 'clamped')
    assert y_at_reset > 0.045
    assert new != old
    ys = [(k, y) for e, k, y in mon.y if e == new]
    assert abs(ys[0][1]) < 1e-12                 # back at the start
    # The reference of the new run starts there too.
    _, r0 = mon.first_r[new]
    assert r0 == 0.0
    commands_move_forward(mon.u)
    r = mon.r[new]
    e = np.array([r[k] - y for k, y in ys if k in r])
    assert len(e) > 400, len(e)
    # The plant jumped by y_at_reset (~0.05),
    # which the old reference and K would have seen as an error.  The
    # bounds are that jump's: far above what a loaded machine gives (two
    # busy processes on both cores: max |e| 8e-3, RMS 2e-3), far below
    # the error the old state would have made.
    assert np.abs(e).max() < 0.5 * y_at_reset, (np.abs(e).max(), y_at_reset)
    # No growth: the second half of the new run is no worse than the first
    # (beyond what a burst of load adds).
    half = len(e) // 2
    rms = [math.sqrt(np.mean(part ** 2)) for part in (e[:half], e[half:])]
    assert rms[1] < 0.2 * y_at_reset, (rms, y_at_reset)
    assert rms[1] < 3 * rms[0] + 0.1 * y_at_reset, (rms, y_at_reset)
    # u stays at the move's size: m a = 0.008 N at the peak (measured
    # about 0.01, 0.014 under load); K's answer to the 0.05 jump would be
    # about 0.09.
    u = np.array([v for ep, _, v in mon.u if ep == new])
    assert np.abs(u).max() < 0.05, np.abs(u).max()
    assert clamped == 0                 # never near max_effort (1e3)
