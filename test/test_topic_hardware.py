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
plant_simulator_node as ros2_control topic-based hardware, over real DDS.

The test plays ``joint_state_topic_hardware_interface/JointStateTopicSystem``
(ros-controls/topic_based_hardware_interfaces 1.1.0,
``src/joint_state_topic_hardware_interface.cpp``): its write() publishes a
JointState with ``name`` = the ``<ros2_control>`` joints in URDF order,
one ``effort`` per joint, ``position`` and ``velocity`` empty and
``header.stamp = now()`` on ``/robot_joint_commands`` with ``QoS(1)``
(reliable, volatile); its read() takes ``/robot_joint_states`` with
``SensorDataQoS`` and reads every non-empty field by index (``.at(i)``).
"""

import os
import re
import shlex
import subprocess

from ff_snap_ros import bringup
from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import plant as pl
from ff_snap_ros.nodes.plant_simulator_node import PlantSimulatorNode
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data,
                       QoSProfile, ReliabilityPolicy)
from rosutil import plant_exit, Probe, spin, spin_for, stop_process
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TS_NS = 5_000_000
JOINTS = ['x', 'y']
URDF_ORDER = ['y', 'x']             # the plugin's order differs from ours
PARAMS = dict(joints=JOINTS, mode='realtime', command_interface='topic_based',
              mass_scale=[1.0, 1.2], frequency_scale=[1.0, 0.9],
              initial_position=[0.0, 0.3])
#: rclcpp::QoS(1): keep last 1, reliable, volatile (the plugin's writer).
PLUGIN_COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)


def plugin_command(probe, effort, names=URDF_ORDER, stamp=None, **fields):
    """Build a JointState exactly as the plugin's write() does."""
    msg = JointState()
    msg.header.stamp = stamp if stamp is not None else \
        probe.get_clock().now().to_msg()
    msg.name = list(names)
    msg.effort = [float(e) for e in effort]
    for field, vals in fields.items():
        setattr(msg, field, vals)
    return msg


def plugin_reads(msg, urdf_joints, interfaces):
    """
    Apply the plugin's read() to one state message; fail where it would.

    Returns ``{joint/interface: value}``.  Like read(): names not in the
    URDF are skipped; each non-empty field is read with ``.at(i)`` (an
    IndexError here, std::out_of_range there) and, if finite, written with
    set_state, which throws for an interface the joint lacks.
    """
    out = {}
    for i, name in enumerate(msg.name):
        if name not in urdf_joints:
            continue
        for field in ('position', 'velocity', 'effort'):
            vals = getattr(msg, field)
            if len(vals) and np.isfinite(vals[i]):
                assert field in interfaces, 'set_state throws: ' + field
                out['%s/%s' % (name, field)] = vals[i]
    return out


def bring_up(ctx, executor, **extra):
    node = PlantSimulatorNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(PARAMS, **extra).items()])
    probe = Probe(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    pub = probe.create_publisher(JointState, '/robot_joint_commands',
                                 PLUGIN_COMMAND_QOS)
    states = probe.listen(JointState, '/robot_joint_states',
                          qos=qos_profile_sensor_data)
    spin(executor, lambda: pub.get_subscription_count() >= 1
         and len(states) >= 2)
    return node, probe, pub, states


def replay(node, k_last):
    """Position, velocity and effort at k Ts from the recorded arrivals."""
    sims = [pl.PlantSimulator(pl.ModalModel().scaled(mass=ms, frequency=fs),
                              5e-3, 20, x0=[p0, 0, 0, 0])
            for ms, fs, p0 in ((1.0, 1.0, 0.0), (1.2, 0.9, 0.3))]
    plant = node.engine.plant
    t, u = plant.t0_ns, np.zeros(2)
    x = np.array([s.x for s in sims])
    expect = {}
    events = list(node.engine.input_events) + [((k_last + 1) * TS_NS, None)]
    for te, ue in events:
        for k in range(-(-t // TS_NS), k_last + 1):
            if k * TS_NS >= te:
                break
            row = []
            for j, s in enumerate(sims):
                a, b, c = s.model.state_space()
                phi, gam = pl.zoh(a, b, (k * TS_NS - t) / 1e9)
                xk = phi @ x[j] + gam * u[j]
                row.append((c @ xk, c @ a @ xk, u[j]))
            expect[k] = np.array(row).T          # (3, J)
        for j, s in enumerate(sims):
            a, b, _ = s.model.state_space()
            phi, gam = pl.zoh(a, b, (te - t) / 1e9)
            x[j] = phi @ x[j] + gam * u[j]
        t = te
        if ue is not None:
            u = np.array(ue)
    return expect


def test_plugin_commands_drive_the_plant_and_states_match_the_core(
        ros, executor):
    """Effort commands in URDF order at the controller's rate: exact."""
    ctx, _ = ros
    node, probe, pub, states = bring_up(ctx, executor)
    sent = []

    def controller():            # a 7 ms update loop: off the 5 ms grid
        # The plugin's writer keeps one sample: a command published before
        # the last one was taken could replace it.  So a tick sends the
        # next command only once the plant has applied the one before
        # (on a loaded machine some ticks send nothing): every command
        # arrives, whatever the machine's speed.
        if len(sent) < 25 and len(node.engine.input_events) == len(sent):
            n = len(sent)
            u = np.array([0.02 * np.sin(0.4 * n), -0.015 * np.cos(0.3 * n)])
            sent.append(u)
            pub.publish(plugin_command(probe, [u[1], u[0]]))   # y, x
    timer = probe.create_timer(0.007, controller)
    spin(executor, lambda: len(node.engine.input_events) >= 25, 60)
    timer.cancel()
    n = len(states)
    spin(executor, lambda: len(states) >= n + 10, 30)
    assert node.rejected == 0
    # Reordered into our joint order, each command applied once, in order.
    applied = [u.tolist() for _, u in node.engine.input_events]
    assert applied == [u.tolist() for u in sent]
    phases = {t % TS_NS for t, _ in node.engine.input_events}
    assert len(phases) > 5                       # not on our sample grid
    # The last state received (the plant may have published more since,
    # still in flight, and the states' QoS is best effort).
    k_last = itf.index_of(itf.stamp_ns(states[-1].header.stamp), TS_NS)
    expect = replay(node, k_last)
    run_scale = np.max([np.abs(v).max(axis=1) for v in expect.values()],
                       axis=0)[:, None]
    checked = 0
    for msg in states:
        # The shape the plugin's read() needs: every field, one finite
        # value per name, the names ours.
        assert sorted(msg.name) == sorted(JOINTS)
        for field in ('position', 'velocity', 'effort'):
            vals = getattr(msg, field)
            assert len(vals) == len(msg.name), field
            assert np.all(np.isfinite(vals)), field
        read = plugin_reads(msg, URDF_ORDER, ('position', 'velocity',
                                              'effort'))
        assert len(read) == 6
        k = itf.index_of(itf.stamp_ns(msg.header.stamp), TS_NS)
        if k not in expect:
            continue
        got = np.array([[read['%s/%s' % (j, f)] for j in JOINTS]
                        for f in ('position', 'velocity', 'effort')])
        # Relative to each field's scale over the run: a velocity near
        # rest (6.7e-7) once differed by 8.7e-19, the rounding of a state
        # whose scale is that of the whole move.
        scale = run_scale + 1e-300
        assert np.all(np.abs(got - expect[k]) <= 1e-12 * scale), (
            k, got, expect[k])
        checked += 1
    assert checked >= 20
    moving = np.array([expect[k][1] for k in expect])
    assert np.abs(moving).max() > 0               # the velocity is real
    # The effort state echoes the held input: the plugin's write() compares
    # it with the command (trigger_joint_command_threshold).
    last = [m for m in states
            if itf.stamp_ns(m.header.stamp) == k_last * TS_NS][0]
    np.testing.assert_array_equal(
        [last.effort[last.name.index(j)] for j in JOINTS], applied[-1])


def test_fields_follow_state_interfaces(ros, executor):
    """state_interfaces:=[position, velocity]: effort stays empty."""
    ctx, _ = ros
    node, probe, pub, states = bring_up(
        ctx, executor, state_interfaces=['velocity', 'position'])
    for msg in states:
        assert len(msg.position) == len(msg.velocity) == 2
        assert len(msg.effort) == 0
        plugin_reads(msg, JOINTS, ('position', 'velocity'))


def test_bad_commands_are_rejected_and_counted(ros, executor):
    """Bad names, lengths, values, fields and stamps: refused, counted."""
    ctx, _ = ros
    node, probe, pub, states = bring_up(ctx, executor)
    nan = float('nan')
    now = probe.get_clock().now().nanoseconds
    bad = [
        plugin_command(probe, [0.1, 0.2], names=['y', 'z']),      # unknown
        plugin_command(probe, [0.1], names=['y']),                # missing
        plugin_command(probe, [0.1, 0.2], names=['y', 'y']),      # repeated
        plugin_command(probe, [0.1, 0.2, 0.3], names=['y', 'x', 'z']),
        plugin_command(probe, [0.1]),                             # length
        plugin_command(probe, [0.1, 0.2, 0.3]),
        plugin_command(probe, [0.1, nan]),                        # value
        plugin_command(probe, [float('inf'), 0.0]),
        plugin_command(probe, [1e300, 0.0]),                      # size
        plugin_command(probe, [0.1, 0.2], position=[0.0, 0.0]),   # field
        plugin_command(probe, [], velocity=[0.0, 0.0]),
        plugin_command(probe, [0.1, 0.2],
                       stamp=itf.to_time(12 * 10 ** 9)),          # sim time
        plugin_command(probe, [0.1, 0.2],
                       stamp=itf.to_time(now + 3600 * 10 ** 9)),
    ]
    for i, msg in enumerate(bad):
        pub.publish(msg)
        spin(executor, lambda i=i: node.counters['command'] == i + 1)
    assert node.rejected == len(bad)
    assert len(node.engine.input_events) == 0     # nothing reached the plant
    # Not yet written by any controller: every effort NaN, not an error.
    pub.publish(plugin_command(probe, [nan, nan]))
    spin(executor, lambda: node.commands_unset == 1)
    # A good one, then an older one arriving after it: out of order.
    good = probe.get_clock().now()
    pub.publish(plugin_command(probe, [0.1, 0.2], stamp=good.to_msg()))
    spin(executor, lambda: len(node.engine.input_events) == 1)
    pub.publish(plugin_command(probe, [0.3, 0.4], stamp=itf.to_time(
        good.nanoseconds - 10 ** 6)))
    spin(executor, lambda: node.rejected == len(bad) + 1)
    # Zero stamp: "now" (a hand-published message).
    pub.publish(plugin_command(probe, [0.5, 0.6], stamp=itf.to_time(0)))
    spin(executor, lambda: len(node.engine.input_events) == 2)
    assert [u.tolist() for _, u in node.engine.input_events] == [
        [0.2, 0.1], [0.6, 0.5]]
    assert node.rejected == len(bad) + 1 and node.commands_unset == 1
    values = dict((v.key, v.value) for v in node.diagnostic_status().values)
    assert values['rejected.command'] == str(len(bad) + 1)
    assert values['commands_unset'] == '1'
    n = len(states)
    spin(executor, lambda: len(states) >= n + 3)   # still publishing


def readme_command():
    text = open(os.path.join(REPO, 'README.md')).read()
    section = text[text.index('### Topic-based hardware'):]
    code = re.search(r'```bash\n(.*?)```', section, re.S).group(1)
    args = shlex.split(code.replace('\\\n', ' '))
    assert args[:4] == ['ros2', 'run', 'ff_snap_ros', 'plant_simulator_node']
    return args[4:]


def test_readme_example_runs_with_the_plugin_defaults(ros, executor,
                                                      sub_env):
    """The README's command: plugin topics by default, measurement moved."""
    ctx, _ = ros
    args = readme_command()
    joints = re.search(r'joints:=\[(.*?)\]', ' '.join(args)).group(1)
    joints = [j.strip() for j in joints.split(',')]
    proc = subprocess.Popen([bringup.executable('plant_simulator_node')]
                            + args, env=sub_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        probe = Probe(ctx)
        executor.add_node(probe)
        pub = probe.create_publisher(JointState, '/robot_joint_commands',
                                     PLUGIN_COMMAND_QOS)
        states = probe.listen(JointState, '/robot_joint_states',
                              qos=qos_profile_sensor_data)
        measured = probe.listen(JointState, '/plant/measurement')
        default = probe.listen(JointState, '/joint_states')
        spin(executor, lambda: pub.get_subscription_count() >= 1
             and len(states) >= 3, 30)
        for _ in range(5):
            pub.publish(plugin_command(probe, [0.05] * len(joints),
                                       names=joints[::-1]))
            spin_for(executor, 0.02)

        # Until the state shows the command applied and the plant moving
        # (a fixed count of states may all come before it on a slow
        # machine).
        def moving():
            last = states[-1]
            return list(last.effort) == [0.05] * len(joints) and \
                last.position[0] > 0 and last.velocity[0] > 0
        spin(executor, moving, 30)
        spin(executor, lambda: len(measured) >= 3, 30)
        last = states[-1]
        assert sorted(last.name) == sorted(joints)
        assert list(last.effort) == [0.05] * len(joints)
        assert last.position[0] > 0 and last.velocity[0] > 0
        # Nothing of this plant's on /joint_states.  (A message of another
        # joint set there is an earlier test's: an in-process node whose
        # participant outlived its test hands its transient-local history
        # to a new reader when the session reuses its domain id; seen once,
        # joints ['x', 'y'] at sim time 0.)
        assert len(measured) >= 3
        assert not [m for m in default if sorted(m.name) == sorted(joints)]
    finally:
        code = stop_process(proc)
        out = proc.stdout.read()
    assert code == 0, out
    assert 'Traceback' not in out


@pytest.mark.parametrize('bad,reason', [
    (dict(mode='lockstep'), 'needs mode:=realtime'),
    (dict(command_interface='serial'), 'command_interface must be'),
    (dict(state_interfaces=['position', 'acceleration']),
     'state_interfaces must be'),
    (dict(state_interfaces=['position', 'position']),
     'state_interfaces must be'),
    (dict(joint_states_topic='/robot joint states'), 'Invalid topic name'),
])
def test_bad_topic_based_parameters_exit_2(bad, reason, sub_env, tmp_path):
    proc = plant_exit(dict(PARAMS, **bad), sub_env, tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert reason in proc.stderr and 'Traceback' not in proc.stderr
