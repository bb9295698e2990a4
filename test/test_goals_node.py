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
Runtime goals over DDS: trajectory_node's ``goal``, ``goal_status``, ``goal_events``.

The whole lockstep loop runs three goals, the second preempting the first
mid-move.  The switch samples the node reports are replayed offline
(``core.goals.replay``) and e(t) must match the ROS run to 1e-9; the
feedforward stream never restarts.  Bad goals are rejected with a reason,
counted, and leave the motion untouched.
"""

import os
import time
import uuid

from action_msgs.msg import GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from ff_snap_ros import bringup
from ff_snap_ros.recording import records
from ff_snap_ros.core import experiment
from ff_snap_ros.core import goals as gl
from ff_snap_ros.core import loop
from ff_snap_ros.nodes.common import (EVENTS_QOS, make_executor, spin_until,
                                      STATUS_QOS)
from ff_snap_ros.nodes.trajectory_node import TrajectoryNode
import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration as Span
from rclpy.node import Node
from rclpy.parameter import Parameter
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SAMPLES = 330


def goal_msg(names, *points, goal_id=None, earliest=None):
    msg = JointTrajectory()
    msg.header.frame_id = str(goal_id or uuid.uuid4())
    msg.joint_names = list(names)
    for i, pos in enumerate(points):
        pt = JointTrajectoryPoint()
        pt.positions = [float(x) for x in pos]
        if earliest is not None:
            pt.time_from_start = Duration(sec=int(earliest[i]), nanosec=int(
                round((earliest[i] % 1) * 1e9)))
        msg.points.append(pt)
    return msg


class Client(Node):
    """A goal publisher and status / event reader, as a user's tool."""

    def __init__(self, context):
        super().__init__('goal_client', context=context)
        self.pub = self.create_publisher(JointTrajectory, 'goal', 10)
        self.events, self.status = [], None
        self.create_subscription(DiagnosticStatus, 'goal_events',
                                 self.events.append, EVENTS_QOS)
        self.create_subscription(GoalStatusArray, 'goal_status',
                                 self._on_status, STATUS_QOS)

    def _on_status(self, msg):
        self.status = msg

    def event(self, goal_id, state):
        name = str(goal_id)
        for ev in self.events:
            if ev.name == name and ev.message.split(':')[0] == state:
                return ev, {kv.key: kv.value for kv in ev.values}
        return None

    def state_of(self, goal_id):
        for st in (self.status.status_list if self.status else []):
            if bytes(st.goal_info.goal_id.uuid) == goal_id.bytes:
                return st.status
        return None


@pytest.mark.parametrize('delay', [0.0, 2.5e-3])
def test_three_goals_through_the_loop_match_offline(domain_id, tmp_path,
                                                    delay):
    """Goals switch on the actuation grid; the offline replay agrees."""
    setup = experiment.paper_setup(move=dict(moves=(0.0,)), samples=SAMPLES,
                                   actuation_delay=delay)
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path))
    names = setup.joints
    ids = [uuid.uuid4() for _ in range(3)]
    plan = [(40, [0.1]), (70, [-0.05]), (200, [0.05])]   # 2nd preempts
    t_start = time.time()
    with bringup.Bringup(cfgs, domain_id=domain_id) as b:
        client = Client(b.context)
        b.executor.add_node(client)
        b.wait_for_graph(timeout=60.0)
        assert b.spin_until(lambda: client.pub.get_subscription_count() > 0,
                            20.0)
        b.reset()
        start = b.watcher.periods
        b.call('/plant_simulator_node/start')
        for (k, target), gid in zip(plan, ids):
            assert b.spin_until(lambda k=k: b.watcher.periods - start >= k,
                                60.0)
            client.pub.publish(goal_msg(names, target, goal_id=gid))
            # Held until trajectory_node's reader has the goal: the loop
            # runs in this thread's executor, so it stands still meanwhile
            # and each goal is planned within a few samples of k, however
            # slow the machine (goal 2 must come while goal 1 moves).
            assert client.pub.wait_for_all_acked(Span(seconds=30.0))
        assert b.spin_until(lambda: b.watcher.periods - start >= SAMPLES,
                            120.0)
        b.wait_for_file(os.path.join(str(tmp_path), 'mr.json'), t_start)
        assert b.spin_until(lambda: client.state_of(ids[2])
                            == GoalStatus.STATUS_SUCCEEDED, 20.0)
        ff = b.nodes['feedforward_node']
        assert ff.ff.restarts == 0
        traj = b.nodes['trajectory_node']
        assert traj.counters['goal'] == 0
        assert client.state_of(ids[0]) == GoalStatus.STATUS_CANCELED
        assert client.state_of(ids[1]) == GoalStatus.STATUS_SUCCEEDED
        switches = []
        for (_, target), gid in zip(plan, ids):
            ev, values = client.event(gid, 'accepted')
            switches.append((int(values['switch_sample_relative']),
                             gl.Goal(np.array([target]), [0.0])))
        assert client.event(ids[1], 'accepted')[1]['method'] == 'stop'
    rec = records.load_run(os.path.join(str(tmp_path), 'mr.npz'))
    bounds = tuple(setup.move[k] for k in 'vajd')
    ref, plans = gl.replay(setup.reference, switches, setup.ts, bounds,
                           offset=delay)
    off = loop.run_method(setup, 'mr', reference=ref)
    scale = np.abs(off.e_fine).max()
    assert np.abs(rec['e_fine'] - off.e_fine).max() <= 1e-9 * scale
    assert np.abs(rec['r_fine'] - off.r_fine).max() <= 1e-12
    assert rec['r_fine'][0, -1] == pytest.approx(0.05, abs=1e-15)
    # Each goal's error stays at the level of one move from rest to rest.
    single = experiment.paper_setup(move=dict(moves=(0.1,)))
    one = loop.run_method(single, 'mr')
    delay = single.move['start_delay']
    move = single.reference.sequences[0].profiles[0].duration
    window = (one.t_fine >= delay) & (one.t_fine < delay + move + 0.05)
    rms_one = np.sqrt(np.mean(one.e_fine[0, window] ** 2))
    for p in plans:
        window = (off.t_fine >= p.switch) & (off.t_fine < p.end + 0.05)
        rms = np.sqrt(np.mean(rec['e_fine'][0, window] ** 2))
        assert rms < 1.5 * rms_one, (p.method, rms, rms_one)
    assert np.abs(rec['e_fine']).max() < 1.5 * np.abs(one.e_fine).max()
    # No jump in u_ff at the switches beyond the single move's steps.
    du = np.abs(np.diff(rec['u_ff'][0])).max()
    assert du <= 1.5 * np.abs(np.diff(one.u_ff[0])).max()


def test_bad_goals_are_rejected_and_the_motion_goes_on(domain_id):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    ex = node = client = None
    try:
        ex = make_executor('single', ctx)
        node = TrajectoryNode(context=ctx, parameter_overrides=[
            Parameter('joints', value=['j1', 'j2']),
            Parameter('sync', value='timer'),
            Parameter('position_max', value=[0.5, 0.5])])
        client = Client(ctx)
        ex.add_node(node)
        ex.add_node(client)
        assert spin_until(ex, lambda: node.epoch is not None, 20.0)
        good = uuid.uuid4()
        client.pub.publish(goal_msg(['j2', 'j1'], [0.2, 0.1], goal_id=good))
        assert spin_until(ex, lambda: client.event(good, 'executing'), 20.0)
        before = node.reference
        bad = [
            (goal_msg(['j1'], [float('nan')]), 'non-finite'),
            (goal_msg(['j1'], [float('inf')]), 'non-finite'),
            (goal_msg(['j3'], [0.0]), 'unknown joints'),
            (goal_msg(['j1', 'j1'], [0.0, 0.0]), 'twice'),
            (goal_msg(['j1']), 'no points'),
            (goal_msg([], [0.0]), 'no joints'),
            (goal_msg(['j1'], [0.6]), 'position limits'),
            (goal_msg(['j1'], [0.1, 0.2]), 'positions for 1 joints'),
            (goal_msg(['j1'], [0.0], goal_id=good), 'already used'),
        ]
        ids = []
        for msg, _ in bad:
            ids.append(uuid.UUID(msg.header.frame_id))
            client.pub.publish(msg)
        assert spin_until(ex, lambda: all(
            client.event(i, 'rejected') and client.state_of(i)
            == GoalStatus.STATUS_ABORTED for i in ids[:-1]), 20.0)
        for (msg, why), gid in zip(bad[:-1], ids[:-1]):
            ev, _ = client.event(gid, 'rejected')
            assert why in ev.message, (why, ev.message)
            assert client.state_of(gid) == GoalStatus.STATUS_ABORTED
        assert node.counters['goal'] == len(bad)
        assert node.reference is before            # the motion goes on
        assert spin_until(ex, lambda: client.state_of(good)
                          == GoalStatus.STATUS_SUCCEEDED, 20.0)
        x = node.reference.evaluate(np.array([1e3]))[:, 0, 0]
        assert np.array_equal(x, [0.1, 0.2])
    finally:
        # Even on a failure: no transient-local writer outlives the test.
        for n in (node, client):
            if n is not None:
                n.destroy_node()
        if ex is not None:
            ex.shutdown()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('goal_frame,shift', [(4, 0.0), (1, 0.0025)])
def test_a_goal_changes_nothing_before_its_switch(domain_id, goal_frame,
                                                  shift):
    """
    Fine grids and samples before the switch are the pre-goal reference's.

    With goal_frame > 1 or a time shift the switch comes after the first
    instant still to evaluate; an earlier goal's layer that ends in between
    must not be folded into its end position there.
    """
    from ff_snap_ros.wire import layouts as itf
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = None
    try:
        node = TrajectoryNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(
                joints=['a', 'b'], moves=[0.02, -0.02], scale=[1.0, -3.0],
                start=[0.1, 0.0], v=0.5, a=20.0, j=2000.0, d=4e5,
                dwell=0.05, start_delay=0.01, sync='measurement', preview=6,
                goal_frame=goal_frame, time_shift=shift).items()])
        fine = []
        node.pub_fine.publish = fine.append
        plans = []
        plan_goal = gl.plan_goal

        def spy(reference, goal, t_s, *args, **kw):
            plans.append((reference, t_s, node.published))
            return plan_goal(reference, goal, t_s, *args, **kw)
        gl.plan_goal = spy
        try:
            rng = np.random.default_rng(3)
            for k in range(150):
                if rng.random() < 0.25:
                    node._on_goal(goal_msg(['a', 'b'], [
                        0.1 + rng.uniform(-0.03, 0.03),
                        rng.uniform(-0.01, 0.01)]))
                node.tick(k)
        finally:
            gl.plan_goal = plan_goal
        assert len(plans) >= 10
        grids = {}
        for m in fine:
            k0, v = itf.unpack_fine(m, ['a', 'b'], 5_000_000, 250_000, 3)
            for i in range(len(v) // 20):
                grids[k0 + i] = v[i * 20:(i + 1) * 20]
        checked = 0
        for old, t_s, published in plans:
            for k, v in grids.items():
                t = (k - node.epoch) * node.ts + node._fine_offsets
                sel = t < t_s
                if k <= published or not sel.any():
                    continue            # sent before the goal, or after
                want = np.transpose(old.evaluate(t[sel]), (1, 0, 2))[..., :3]
                np.testing.assert_allclose(v[sel], want, rtol=0, atol=1e-12)
                checked += 1
        assert checked > 0
    finally:
        if node is not None:     # even on a failure: no writer outlives it
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
