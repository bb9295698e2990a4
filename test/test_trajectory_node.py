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

"""trajectory_node over real DDS: in-process and as a ros2-run process."""

import subprocess
import time

from ff_snap_ros import bringup
from ff_snap_ros.wire import cdr
from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.nodes.trajectory_node import TrajectoryNode
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rosutil import (deliver, node_exit, Probe, set_params, spin, spin_for,
                     stop_process)
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

pytestmark = pytest.mark.ros
TS_NS = 5_000_000
PARAMS = dict(joints=['a', 'b'], moves=[0.02, -0.02], scale=[1.0, -3.0],
              start=[0.1, 0.0], v=0.5, a=20.0, j=2000.0, d=4e5, dwell=0.05,
              start_delay=0.01, sync='measurement', preview=6,
              fine_layout='trajectory', fine_batch=1, reference_batch=1)


def planned():
    return tr.plan_joints(2, [0.02, -0.02], 0.5, 20.0, 2000.0, 4e5,
                          scale=[1.0, -3.0], start=[0.1, 0.0], dwell=0.05,
                          delay=0.01)


def received_samples(msgs):
    """Sample index -> states (J, 5) from reference messages."""
    out = {}
    for m in msgs:
        k0, x = itf.unpack_reference(m, ['a', 'b'], TS_NS)
        for p in range(x.shape[0]):
            out[k0 + p] = x[p]
    return out


def drive(executor, probe, got, first, count, topic='joint_states'):
    pub = probe.pubs[topic]
    for k in range(first, first + count):
        pub.publish(itf.pack_joint_values(['a', 'b'], k, TS_NS, [0.0, 0.0]))
        spin(executor, lambda: received_samples(got).get(k + 6) is not None)


def bring_up(ctx, executor, params):
    """Start a trajectory_node with the given parameters, and a probe."""
    node = TrajectoryNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    probe = Probe(ctx)
    for n in (node, probe):
        executor.add_node(n)
    return node, probe


def fine_periods(msgs, batch):
    """Return the periods the fine-grid messages carry; check each size."""
    ks = []
    for m in msgs:
        k, v = itf.unpack_fine(m, ['a', 'b'], TS_NS, 250_000, derivatives=3)
        p = len(v) // 20
        assert p <= min(batch, 6 + 1)
        ks += range(k, k + p)
    return ks


def check_against_planner(samples, epoch, ref):
    ks = sorted(samples)
    x = np.stack([samples[k] for k in ks])            # (K, J, 5)
    expect = ref.evaluate((np.array(ks) - epoch) * 0.005)  # (J, K, 5)
    expect = np.transpose(expect, (1, 0, 2))
    scale = np.max(np.abs(expect), axis=(0, 1))
    err = np.max(np.abs(x - expect), axis=(0, 1)) / scale
    assert np.all(err <= 1e-12), err


@pytest.mark.parametrize('layout,batch', [('trajectory', 1), ('compact', 4),
                                          ('compact', 50)])
def test_in_process_samples_match_planner(ros, executor, layout, batch):
    """Samples and fine grids exact; every period once, in order."""
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(
        PARAMS, fine_layout=layout, fine_batch=batch))
    got = probe.listen(JointTrajectory, 'reference')
    fine = probe.listen(itf.FINE_TYPES[layout], 'reference_fine')
    probe.publisher(JointState, 'joint_states')
    spin(executor, lambda: probe.matched('/joint_states', subscribers=1)
         and probe.matched('/reference', publishers=1))
    drive(executor, probe, got, 1000, 60)
    samples = received_samples(got)
    assert min(samples) == 1000 and max(samples) == 1059 + 6
    check_against_planner(samples, 1000, planned())
    # Fine grid: exact r(t) at k Ts + i h, sent ahead in whole batches (at
    # most preview + 1 periods: a period is final once its sample is out).
    # Waited for: the last grids may come after the last reference.
    spin(executor, lambda: (fine_periods(fine, batch) or [0])[-1] >= 1059,
         30)
    ks = fine_periods(fine, batch)
    vals = [itf.unpack_fine(m, ['a', 'b'], TS_NS, 250_000, derivatives=3)[1]
            for m in fine]
    assert ks == list(range(1000, ks[-1] + 1)) and ks[-1] >= 1059
    t = (np.array(ks)[:, None] - 1000) * 0.005 + np.arange(20) * 0.00025
    np.testing.assert_allclose(np.concatenate(vals),
                               np.transpose(planned().evaluate(t.ravel()),
                                            (1, 0, 2))[:, :, :3],
                               rtol=0, atol=1e-12)


def test_actuation_reference_is_on_the_grid_where_the_input_acts(
        ros, executor):
    """D: moves start D later; actuation_reference is r(k Ts + D)."""
    ctx, _ = ros
    delay = 1.75e-3
    node, probe = bring_up(ctx, executor, dict(PARAMS,
                                               actuation_delay=delay))
    got = probe.listen(JointTrajectory, 'reference')
    act = probe.listen(JointTrajectory, 'actuation_reference')
    probe.publisher(JointState, 'joint_states')
    spin(executor, lambda: probe.matched('/joint_states', subscribers=1)
         and probe.matched('/actuation_reference', publishers=1))
    drive(executor, probe, act, 0, 40)
    ref = tr.plan_joints(2, [0.02, -0.02], 0.5, 20.0, 2000.0, 4e5,
                         scale=[1.0, -3.0], start=[0.1, 0.0], dwell=0.05,
                         delay=0.01 + delay)
    spin(executor, lambda: received_samples(got).get(45) is not None)
    check_against_planner(received_samples(got), 0, ref)
    samples = received_samples(act)
    ks = sorted(samples)
    expect = np.transpose(ref.evaluate(np.array(ks) * 0.005 + delay),
                          (1, 0, 2))
    np.testing.assert_allclose(np.stack([samples[k] for k in ks]), expect,
                               rtol=1e-12, atol=1e-15)


def test_timer_mode_on_sim_time(ros, executor):
    """sync=timer follows /clock with use_sim_time."""
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, dict(PARAMS, sync='timer',
                                               use_sim_time=True,
                                               actuation_delay=0.0))
    got = probe.listen(JointTrajectory, 'reference')
    clock = probe.publisher(Clock, '/clock')
    spin(executor, lambda: probe.matched('/clock', subscribers=1))
    # The reference starts once its reader (the probe) has been matched
    # for START_SETTLE of wall time: the clock goes on until 30 samples of
    # it have come (on a slow machine the last ticks come later).

    def enough():
        ks = received_samples(got)
        return ks and max(ks) >= min(ks) + 30
    k, end = 200, time.monotonic() + 60
    while not enough() and time.monotonic() < end:
        clock.publish(Clock(clock=itf.to_time(k * TS_NS)))
        spin_for(executor, 0.01)
        k += 1
    samples = received_samples(got)
    assert enough(), sorted(samples)
    check_against_planner(samples, min(samples), planned())


def test_runtime_rejection_keeps_running(ros, executor):
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, PARAMS)
    got = probe.listen(JointTrajectory, 'reference')
    probe.publisher(JointState, 'joint_states')
    spin(executor, lambda: probe.matched('/joint_states', subscribers=1))
    res = set_params(node, v=-1.0)[0]          # outside the declared range
    assert not res.successful and 'out of range' in res.reason
    res = set_params(node, v=0.0)[0]           # in range, but infeasible
    assert not res.successful and 'v must be finite and > 0' in res.reason
    res = set_params(node, scale=[1.0])[0]
    assert not res.successful and 'scale' in res.reason
    # Absurd values and unbounded cost, refused before any planning.
    for bad, why in ((dict(repeat=1000000), 'out of range'),
                     (dict(a=1e300), 'out of range'),
                     (dict(start_delay=1e300), 'out of range'),
                     (dict(moves=[1e300]), 'must lie in'),
                     (dict(moves=[0.01] * 11, repeat=10000), 'at most'),
                     (dict(d=1e-300), 'no plan'),
                     (dict(dwell=3600.0, repeat=10000), 'lasts')):
        res = node.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in bad.items()])
        assert not res.successful and why in res.reason, (bad, res.reason)
    assert node.get_parameter('v').value == 0.5
    drive(executor, probe, got, 0, 10)
    check_against_planner(received_samples(got), 0, planned())
    # A bad measurement (unknown joint) is rejected and logged; still alive.
    probe.pubs['joint_states'].publish(itf.pack_joint_values(
        ['a', 'zz'], 10, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: node.rejected == 1)
    drive(executor, probe, got, 10, 5)


def test_subprocess_with_remap_and_params_file(ros, executor, sub_env,
                                               tmp_path):
    ctx, _ = ros
    pfile = bringup.write_params_file(tmp_path / 'traj.yaml',
                                      'trajectory_node', PARAMS)
    cmd = [bringup.executable('trajectory_node'), '--ros-args',
           '--params-file', str(pfile), '-r', 'reference:=/test/ref',
           '-r', 'joint_states:=/stage/y']
    proc = subprocess.Popen(cmd, env=sub_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        probe = Probe(ctx)
        executor.add_node(probe)
        got = probe.listen(JointTrajectory, '/test/ref')
        probe.publisher(JointState, '/stage/y')
        spin(executor, lambda: probe.matched('/stage/y', subscribers=1)
             and probe.matched('/test/ref', publishers=1), timeout=30)
        drive(executor, probe, got, 500, 40, topic='/stage/y')
        check_against_planner(received_samples(got), 500, planned())
    finally:
        assert stop_process(proc) == 0


def test_a_tiny_snap_bound_is_refused_and_the_process_lives(
        ros, executor, sub_env, tmp_path):
    """
    ``ros2 param set /trajectory_node d 1e-300``: refused, the node lives.

    The paper's move with d = 1e-300 divided by zero in the planner, an
    exception the parameter callback did not catch: the process died.
    The planner now refuses it (a ConfigurationError naming d and the
    reason), so the set is refused with that reason and d keeps its
    value, over a real SetParameters call to a node process; the node
    keeps publishing its reference and its /diagnostics.  A refused
    parameter is answered to its caller (and logged): it is not counted
    among the rejected inputs there (``rejected`` stays 0).
    """
    from diagnostic_msgs.msg import DiagnosticArray
    ctx, _ = ros
    proc = node_process(tmp_path, sub_env,
                        dict(PARAMS, moves=[0.05, -0.05], sync='timer'))
    try:
        probe = Probe(ctx)
        executor.add_node(probe)
        refs = probe.listen(JointTrajectory, 'reference')
        reports = probe.listen(DiagnosticArray, '/diagnostics', qos=10)
        spin(executor, lambda: len(refs) > 5, timeout=30)
        res = set_params_of(executor, probe, d=1e-300)
        assert not res.successful
        assert 'no plan for d = 1e-300' in res.reason, res.reason
        assert params_of(executor, probe, 'd')[0].double_value == 4e5
        n, m = len(refs), len(reports)
        spin(executor, lambda: len(refs) > n + 20 and any(
            st.hardware_id == '/trajectory_node'
            for arr in reports[m:] for st in arr.status), timeout=30)
        assert proc.poll() is None
        status = [st for arr in reports[m:] for st in arr.status
                  if st.hardware_id == '/trajectory_node'][-1]
        assert {kv.key: kv.value for kv in status.values}['rejected'] == '0'
    finally:
        assert stop_process(proc) == 0
    assert 'parameter change rejected: no plan for d = 1e-300' in \
        proc.stdout.read()


def test_empty_moves_in_a_params_file_hold_until_a_goal(ros, executor,
                                                        sub_env, tmp_path):
    """
    ``moves: []`` in a params file: no planned motion, said, goals move it.

    rclpy 7.1 gives an empty YAML list as an unset parameter (it cannot
    type it): the node silently ran the default moves, and its own
    ``moves`` stayed unset, so every later plan parameter change was
    refused with a TypeError.  Now an empty ``moves`` is a hold at
    ``start`` (the parameter's description says so, and the node at
    start-up), typed as an empty double array; an empty per-joint list
    (``scale: []``) is its default for every joint.  A goal then moves the
    reference, and a plan parameter can change.
    """
    from rcl_interfaces.msg import ParameterType
    from trajectory_msgs.msg import JointTrajectoryPoint
    ctx, _ = ros
    proc = node_process(tmp_path, sub_env, dict(PARAMS, moves=[], scale=[]))
    assert 'moves: []' in (tmp_path / 'traj.yaml').read_text()
    try:
        probe = Probe(ctx)
        executor.add_node(probe)
        got = probe.listen(JointTrajectory, 'reference')
        probe.publisher(JointState, 'joint_states')
        goal = probe.publisher(JointTrajectory, 'goal')
        spin(executor, lambda: probe.matched('/joint_states', subscribers=1)
             and probe.matched('/goal', subscribers=1), timeout=30)
        moves, scale = params_of(executor, probe, 'moves', 'scale')
        assert moves.type == ParameterType.PARAMETER_DOUBLE_ARRAY
        assert list(moves.double_array_value) == []
        assert list(scale.double_array_value) == [1.0, 1.0]
        drive(executor, probe, got, 0, 40)
        x = np.stack([v for _, v in sorted(received_samples(got).items())])
        np.testing.assert_array_equal(x[:, :, 0], [[0.1, 0.0]] * len(x))
        assert not np.any(x[:, :, 1:])
        msg = JointTrajectory(joint_names=['a', 'b'], points=[
            JointTrajectoryPoint(positions=[0.12, 0.0])])
        msg.header.frame_id = '0123456789abcdef0123456789abcdef'
        goal.publish(msg)
        drive(executor, probe, got, 40, 60)
        x = received_samples(got)
        assert x[105][0, 0] > 0.1 and x[105][1, 0] == 0.0
        res = set_params_of(executor, probe, v=0.4)
        assert res.successful, res.reason
    finally:
        assert stop_process(proc) == 0
    out = proc.stdout.read()
    assert 'moves is empty: no planned motion, the reference holds' in out


def node_process(tmp_path, sub_env, params):
    """Start trajectory_node as a process from a params file (traj.yaml)."""
    pfile = bringup.write_params_file(tmp_path / 'traj.yaml',
                                      'trajectory_node', params)
    return subprocess.Popen([bringup.executable('trajectory_node'),
                             '--ros-args', '--params-file', str(pfile)],
                            env=sub_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _call(executor, probe, srv, service, request):
    client = probe.create_client(srv, '/trajectory_node/' + service)
    spin(executor, client.service_is_ready, timeout=30)
    fut = client.call_async(request)
    spin(executor, fut.done, timeout=30)
    return fut.result()


def set_params_of(executor, probe, **values):
    """Set trajectory_node's parameters over SetParameters: one result."""
    from rcl_interfaces.srv import SetParameters
    return _call(executor, probe, SetParameters, 'set_parameters',
                 SetParameters.Request(parameters=[
                     Parameter(k, value=v).to_parameter_msg()
                     for k, v in values.items()])).results[0]


def params_of(executor, probe, *names):
    """Return trajectory_node's values of ``names`` over GetParameters."""
    from rcl_interfaces.srv import GetParameters
    return _call(executor, probe, GetParameters, 'get_parameters',
                 GetParameters.Request(names=list(names))).values


def test_an_empty_list_without_a_meaning_is_refused_at_start(sub_env,
                                                             tmp_path):
    """``joints: []`` ran as the default ['joint1']; now exit 2, why."""
    proc = node_exit('trajectory_node', dict(joints=[]), sub_env, tmp_path)
    assert 'joints: []' in (tmp_path / 'p.yaml').read_text()
    assert proc.returncode == 2
    assert 'joints is given no value: an empty list' in proc.stderr


def test_invalid_parameters_exit_nonzero(sub_env, tmp_path):
    bad = dict(PARAMS, v=0.0)
    pfile = bringup.write_params_file(tmp_path / 'bad.yaml',
                                      'trajectory_node', bad)
    proc = subprocess.run([bringup.executable('trajectory_node'),
                           '--ros-args', '--params-file', str(pfile)],
                          env=sub_env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'v must be finite and > 0' in proc.stderr


def test_far_future_measurements_refused_and_the_node_lives(ros, executor):
    """2^31 s or 1000 samples ahead: refused, no huge message, no crash."""
    ctx, _ = ros
    node, probe = bring_up(ctx, executor, PARAMS)
    got = probe.listen(JointTrajectory, 'reference')
    probe.publisher(JointState, 'joint_states')
    spin(executor, lambda: probe.matched('/joint_states', subscribers=1)
         and probe.matched('/reference', publishers=1))
    drive(executor, probe, got, 0, 5)
    pub = probe.pubs['joint_states']
    for k in (2 ** 31 * 200, 1000 + 4, 10 ** 5):
        pub.publish(itf.pack_joint_values(['a', 'b'], k, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: node.counters['measurement'] == 3)
    drive(executor, probe, got, 5, 10)             # the stream goes on
    assert max(len(m.points) for m in got) <= 1 + 6
    assert max(received_samples(got)) == 14 + 6


def test_a_foreign_frame_id_on_the_measurement_is_served(ros):
    """A robot's joint_states (frame_id 'base_link') drives the node."""
    ctx, _ = ros
    node = TrajectoryNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(
            PARAMS, fine_layout='compact', fine_batch=4).items()])
    try:
        fine = []
        node.pub_fine.publish = fine.append
        for k, frame in enumerate(['0123456789ab', 'base_link',
                                   'base_link']):
            msg = itf.pack_joint_values(['a', 'b'], 1000 + k, TS_NS,
                                        [0.0, 0.0])
            msg.header.frame_id = frame
            deliver(node, 'joint_states', msg)
        assert node.last_tick == 1002
        assert {itf.epoch_of(m) for m in fine[1:]} == {
            itf.epoch_id('base_link')}
    finally:
        node.destroy_node()      # even on a failure: no writer outlives it


def test_timer_mode_restarts_on_the_plant_s_new_run_only(ros):
    """
    sync=timer: a new epoch of the simulated plant restarts the reference.

    Its first epoch does not (the reference runs from the first tick);
    a robot's frame_id ('base_link', then 'odom') never does; a loop epoch
    with other joints is refused.  The restarted reference starts at the
    start and carries the plant's epoch.
    """
    ctx, _ = ros
    node = TrajectoryNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(PARAMS,
                                               sync='timer').items()])
    try:
        got = []                   # the reference, read back from its bytes
        node.pub.publish = lambda data: got.append(
            cdr.decode_joint_trajectory(data))

        def y(frame, names=('a', 'b')):
            msg = itf.pack_joint_values(list(names), 0, TS_NS,
                                        [0.0] * len(names))
            msg.header.frame_id = frame
            return msg
        for frame in ('base_link', 'odom', 'a1' * 6):
            deliver(node, 'joint_states', y(frame))
        for k in range(100, 140):
            node.tick(k)
        assert node.epoch == 100 and not node.epoch_changes
        assert {itf.epoch_of(m) for m in got} == {node.session}
        deliver(node, 'joint_states', y('c3' * 6, names=('a',)))  # other joints
        assert node.rejected == 1 and node.epoch == 100
        deliver(node, 'joint_states', y('b2' * 6))                # the plant reset
        assert node.epoch_changes['measurement'] == 1 and node.epoch is None
        n = len(got)
        node.tick(140)
        k0, x = itf.unpack_reference(got[n], ['a', 'b'], TS_NS)
        assert k0 == 140 and itf.epoch_of(got[n]) == 'b2' * 6
        np.testing.assert_array_equal(x[0, :, 0], [0.1, 0.0])   # the start
    finally:
        node.destroy_node()      # even on a failure: no writer outlives it


def test_fine_batch_beyond_stamp_window_is_refused_at_start(ros):
    from ff_snap_ros.core.errors import ConfigurationError
    ctx, _ = ros
    with pytest.raises(ConfigurationError, match='must not exceed'):
        TrajectoryNode(context=ctx, parameter_overrides=[
            Parameter('fine_batch', value=300)])
