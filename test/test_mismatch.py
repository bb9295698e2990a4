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
Nodes whose peers run in another mode, ts, joints or actuation delay.

Real nodes over DDS, in one process: each mismatch is logged once as an
ERROR that names the parameter and both values, counted on /diagnostics
(``mismatch.<kind>``, level ERROR), and the peer's messages are refused
(but for the actuation delay, with which the loop still runs).
"""

from diagnostic_msgs.msg import DiagnosticStatus
from ff_snap_ros.nodes.feedback_node import FeedbackNode
from ff_snap_ros.nodes.feedforward_node import FeedforwardNode
from ff_snap_ros.nodes.logger_node import LoggerNode
from ff_snap_ros.nodes.plant_simulator_node import PlantSimulatorNode
from ff_snap_ros.nodes.trajectory_node import TrajectoryNode
from ff_snap_ros.wire import layouts as itf
import pytest
from rclpy.parameter import Parameter
from rosutil import Probe, spin, spin_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.ros


def make(ctx, executor, cls, **params):
    node = cls(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    executor.add_node(node)
    return node


def diagnostics(node):
    """Return the level and values the node's next report carries."""
    st = node.diagnostic_status()
    return st.level, {kv.key: kv.value for kv in st.values}, st.message


def reported(node, kind, topic, executor, count=20):
    """
    Spin until ``count`` messages of a ``kind`` mismatch were counted.

    Return the one ERROR said of ``topic``'s writer.
    """
    head = 'mismatch (%s): %s from ' % (kind, topic)
    spin(executor, lambda: node.peers.counts[kind] >= count and any(
        t.startswith(head) for t in node.peers.reports), 60)
    texts = [t for t in node.peers.reports if t.startswith(head)]
    assert len(texts) == 1, node.peers.reports      # said once
    return texts[0]


def test_a_lockstep_plant_against_real_time_nodes(ros, executor):
    """The measured first hour: a plant in lockstep, the rest bare."""
    ctx, _ = ros
    plant = make(ctx, executor, PlantSimulatorNode, mode='lockstep',
                 autostart=False, input_timeout=0.01,
                 lockstep_wait_limit=0.02)
    traj = make(ctx, executor, TrajectoryNode)
    fb = make(ctx, executor, FeedbackNode, use_feedforward=False)
    probe = Probe(ctx)
    executor.add_node(probe)
    commands = probe.listen(Float64MultiArray, 'effort_command')
    spin(executor, lambda: plant.pub_y.get_subscription_count() >= 2, 30)
    plant.engine.begin()
    text = reported(traj, 'mode', '/joint_states', executor)
    assert "mode 'lockstep'" in text and "sync 'timer'" in text
    assert 'set sync:=measurement here, or mode:=realtime there' in text
    assert '/plant_simulator_node' in text
    text = reported(fb, 'mode', '/joint_states', executor)
    assert 'max_measurement_age 0.01 s' in text
    assert 'set max_measurement_age:=0 here, or mode:=realtime there' in text
    # Refused: feedback_node sends no command for a lockstep measurement,
    # and trajectory_node does not follow the lockstep plant's epochs.
    assert not commands and fb.last_k is None
    assert traj._plant_frame is None
    for node, kind in ((traj, 'mode'), (fb, 'mode')):
        level, values, message = diagnostics(node)
        assert level == DiagnosticStatus.ERROR
        assert int(values['mismatch.%s' % kind]) >= 20
        assert message.startswith('mismatch with a peer (')
        assert kind in message.split(';')[0]
    # The plant counted every sample it waited for in vain.
    assert plant.engine.missed_inputs >= 10


def test_the_same_loop_in_lockstep_has_no_mismatch(ros, executor):
    ctx, _ = ros
    plant = make(ctx, executor, PlantSimulatorNode, mode='lockstep',
                 autostart=False, input_timeout=5.0)
    traj = make(ctx, executor, TrajectoryNode, sync='measurement')
    fb = make(ctx, executor, FeedbackNode, use_feedforward=False,
              input_timeout=1.0, max_measurement_age=0.0)
    spin(executor, lambda: plant.pub_y.get_subscription_count() >= 2
         and plant.command_sub.get_publisher_count() >= 1, 30)
    plant.engine.begin()
    spin(executor, lambda: plant.engine.k >= 40, 60)
    for node in (plant, traj, fb):
        assert not node.peers.counts and not node.peers.reports
        assert 'mismatch' not in diagnostics(node)[2]
    assert plant.engine.missed_inputs == 0


def test_another_ts_is_refused(ros, executor):
    ctx, _ = ros
    make(ctx, executor, PlantSimulatorNode, ts=0.01, actuation_delay=0.002)
    fb = make(ctx, executor, FeedbackNode, use_feedforward=False)
    traj = make(ctx, executor, TrajectoryNode, ts=0.004)
    ff = make(ctx, executor, FeedforwardNode)
    text = reported(fb, 'ts', '/joint_states', executor)
    assert 'has ts 0.01 s, this node 0.005 s' in text
    assert 'set ts:=0.01 here, or ts:=0.005 there' in text
    assert fb.last_k is None and not fb.counters['measurement']
    # The reference on another grid, and the plant's seen by trajectory_node.
    text = reported(fb, 'ts', '/reference', executor)
    assert 'set ts:=0.004 here, or ts:=0.005 there' in text
    text = reported(ff, 'ts', '/actuation_reference', executor)
    assert 'set ts:=0.004 here, or ts:=0.005 there' in text
    assert ff.computed == 0 and not fb.r
    text = reported(traj, 'ts', '/joint_states', executor)
    assert 'set ts:=0.01 here, or ts:=0.004 there' in text


def test_other_joints_or_another_order_are_refused(ros, executor, tmp_path):
    ctx, _ = ros
    plant = make(ctx, executor, PlantSimulatorNode, joints=['a', 'b'])
    fb = make(ctx, executor, FeedbackNode, joints=['b', 'a'],
              use_feedforward=False)
    logger = make(ctx, executor, LoggerNode, joints=['a'],
                  output_dir=str(tmp_path))
    probe = Probe(ctx)
    executor.add_node(probe)
    commands = probe.listen(Float64MultiArray, 'effort_command')
    text = reported(fb, 'joints', '/joint_states', executor)
    assert 'has joints [a, b], this node [b, a] (another order)' in text
    assert 'set joints:=[a, b] here, or joints:=[b, a] there' in text
    text = reported(logger, 'joints', '/joint_states', executor)
    assert 'has joints [a, b], this node [a]:' in text
    assert 'set joints:=[a, b] here, or joints:=[a] there' in text
    spin_for(executor, 0.2)
    assert not commands and fb.last_k is None
    assert logger.received == 0
    assert plant.joints == ['a', 'b']


def test_another_actuation_delay_is_said_and_the_loop_runs(ros, executor):
    ctx, _ = ros
    plant = make(ctx, executor, PlantSimulatorNode)
    traj = make(ctx, executor, TrajectoryNode, actuation_delay=0.0025)
    text = reported(traj, 'actuation_delay', '/joint_states', executor)
    assert 'applies u[k] from k Ts + 0.005 s' in text
    assert 'this node plans moves and actuation_reference for 0.0025 s' \
        in text
    assert 'set actuation_delay:=0.005 here, or actuation_delay:=0.0025 ' \
        'there' in text
    assert 'The loop runs on' in text
    # Not refused: trajectory_node follows the plant's runs.
    assert traj._plant_frame is not None
    assert itf.epoch_id(traj._plant_frame) == plant.run_epoch
    level, values, _ = diagnostics(traj)
    assert level == DiagnosticStatus.ERROR
    assert int(values['mismatch.actuation_delay']) >= 20


def test_the_plant_says_its_timing_on_the_wire(ros, executor):
    """joint_states carries the plant's epoch, ts, mode and D."""
    ctx, _ = ros
    plant = make(ctx, executor, PlantSimulatorNode, ts=0.004)
    probe = Probe(ctx)
    executor.add_node(probe)
    got = probe.listen(JointState, 'joint_states')
    spin(executor, lambda: got, 30)
    frame = got[-1].header.frame_id
    assert frame == '%s;ts=4000000;mode=realtime;actuation_delay=4000000' \
        % plant.run_epoch
    assert itf.epoch_of(got[-1]) == plant.run_epoch
    assert itf.frame_timing(frame) == {'ts': 4000000, 'mode': 'realtime',
                                       'actuation_delay': 4000000}
