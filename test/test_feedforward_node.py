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

"""feedforward_node over real DDS."""

import time

from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import jtc
from ff_snap_ros.core import ptc
from ff_snap_ros.core.plant import ModalModel
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.nodes.feedforward_node import FeedforwardNode, JTC_QOS
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosutil import Probe, set_params, spin
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

pytestmark = pytest.mark.ros
TS_NS = 5_000_000
JOINTS = ['a', 'b']
THETA = [0.01, 4e-4, 3.5e-9, 0.02, 8e-4, 7e-9]


def reference(k):
    ref = tr.plan_joints(2, [0.05, -0.05], 0.5, 20.0, 2000.0, 4e5,
                         scale=[1.0, 2.0], dwell=0.05, delay=0.01)
    return np.transpose(ref.evaluate(np.arange(k) * 0.005), (1, 0, 2))


def make(ctx, executor, cli_args=None, **params):
    p = dict(joints=JOINTS, theta=THETA, timed_output=False,
             stamped_output=True)
    p.update(params)
    node = FeedforwardNode(context=ctx, cli_args=cli_args,
                           parameter_overrides=[
                               Parameter(k, value=v) for k, v in p.items()])
    probe = Probe(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    out = probe.listen(JointState, 'feedforward_stamped')
    probe.blocks = probe.listen(JointTrajectory, 'feedforward_block')
    pub = probe.publisher(JointTrajectory, 'actuation_reference')
    spin(executor, lambda: probe.matched('/actuation_reference',
                                         subscribers=1)
         and probe.matched('/feedforward_stamped', publishers=1))
    return node, probe, out, pub


def values(msgs):
    got = {}
    for m in msgs:
        k, v = itf.unpack_joint_values(m, JOINTS, TS_NS, 'effort')
        got[k] = v
    return got


@pytest.mark.parametrize('diff', ['mr', 'bd'])
def test_stream_over_ros_equals_batch(ros, executor, diff):
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor, differentiator=diff)
    x = reference(150)
    k0 = 7000
    for i in range(0, 150, 3):           # messages of 3 samples
        pub.publish(itf.pack_reference(JOINTS, k0 + i, TS_NS, x[i:i + 3]))
    preview = ffm.preview_samples((1, 2, 4), diff)
    spin(executor, lambda: len(out) >= 150 - preview - 4)
    got = values(out)
    # The loop's copy, feedforward_block: the same values, those that one
    # reference message defines in one block (fewer blocks than messages).
    spin(executor, lambda: sum(len(m.points) for m in probe.blocks)
         >= len(got))
    blocks = {}
    for m in probe.blocks:
        kb, vb = itf.unpack_effort_block(m, JOINTS, TS_NS)
        blocks.update((kb + p, v) for p, v in enumerate(vb))
    assert set(got) <= set(blocks) and len(probe.blocks) <= 50
    assert all(blocks[k].tolist() == v.tolist() for k, v in got.items())
    batch = ffm.feedforward(np.transpose(x, (1, 0, 2)),
                            np.reshape(THETA, (2, 3)), 0.005,
                            differentiator=diff)
    ks = sorted(got)
    assert ks[0] == k0
    np.testing.assert_allclose(np.array([got[k] for k in ks]).T,
                               batch[:, :len(ks)], rtol=0,
                               atol=1e-12 * np.abs(batch).max())


def test_ptc_over_ros_equals_batch_and_has_no_theta(ros, executor):
    """inversion: ptc of the model.* parameters (the paper's by default)."""
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor, inversion='ptc')
    x = reference(150)
    k0 = 7000
    for i in range(0, 150, 3):
        pub.publish(itf.pack_reference(JOINTS, k0 + i, TS_NS, x[i:i + 3]))
    spin(executor, lambda: len(out) >= 150 - 4)
    got = values(out)
    batch, _ = ptc.ptc_feedforward(ModalModel(), 0.005,
                                   np.transpose(x, (1, 0, 2)))
    ks = sorted(got)
    assert ks[0] == k0 and node.ff.preview == 4
    np.testing.assert_array_equal(np.array([got[k] for k in ks]).T,
                                  batch[:, :len(ks)])
    res = set_params(node, theta=THETA)[0]
    assert not res.successful and 'no theta' in res.reason


def test_live_theta_validation_and_frame_boundary(ros, executor):
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor)
    for bad, why in (([1.0, 2.0], 'theta must have 2 x 3 = 6 entries'),
                     ([float('nan')] * 6, 'non-finite')):
        res = set_params(node, theta=bad)[0]
        assert not res.successful and why in res.reason
    x = reference(80)
    for i in range(40):
        pub.publish(itf.pack_reference(JOINTS, i, TS_NS, x[i:i + 1]))
    spin(executor, lambda: len(out) >= 36)
    new = list(2 * np.array(THETA))
    assert set_params(node, theta=new)[0].successful
    emitted = node.stream.emitted
    for i in range(40, 80):
        pub.publish(itf.pack_reference(JOINTS, i, TS_NS, x[i:i + 1]))
    spin(executor, lambda: len(out) >= 76)
    got = values(out)
    b0 = ffm.feedforward(np.transpose(x, (1, 0, 2)),
                         np.reshape(THETA, (2, 3)), 0.005)
    b1 = ffm.feedforward(np.transpose(x, (1, 0, 2)),
                         np.reshape(new, (2, 3)), 0.005)
    switch = -(-emitted // 4) * 4
    for k in sorted(got):
        expect = b0[:, k] if k < switch else b1[:, k]
        np.testing.assert_allclose(got[k], expect, rtol=0,
                                   atol=1e-12 * np.abs(b1).max())


def test_bad_reference_rejected_and_node_keeps_going(ros, executor):
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor)
    x = reference(20)
    pub.publish(itf.pack_reference(['a', 'zz'], 0, TS_NS, x[:1]))
    bad = itf.pack_reference(JOINTS, 0, TS_NS, x[:1])
    bad.points[0].positions = [float('nan'), 0.0]
    pub.publish(bad)
    spin(executor, lambda: node.rejected == 2)
    for i in range(20):
        pub.publish(itf.pack_reference(JOINTS, i, TS_NS, x[i:i + 1]))
    spin(executor, lambda: len(out) >= 16)
    # A gap restarts the stream and is counted.
    pub.publish(itf.pack_reference(JOINTS, 40, TS_NS, x[:1]))
    spin(executor, lambda: node.gaps == 1)


def test_late_reference_gives_zeros_on_the_timer(ros, executor):
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor, timed_output=True)
    timed = probe.listen(Float64MultiArray, 'feedforward')
    x = reference(8)
    # Reference for samples far in the past: nothing is due now.
    pub.publish(itf.pack_reference(JOINTS, 0, TS_NS, x))
    spin(executor, lambda: len(timed) >= 5 and node.late >= 3)
    assert all(list(m.data) == [0.0, 0.0] for m in timed)


def test_orders_beyond_the_reference_are_refused_at_start(ros):
    from ff_snap_ros.core.errors import ConfigurationError
    ctx, _ = ros
    for diff, orders in (('mr', [1, 2, 6]), ('sampled', [1, 2, 4, 5])):
        with pytest.raises(ConfigurationError, match='reference carries 5'):
            FeedforwardNode(context=ctx, parameter_overrides=[
                Parameter('differentiator', value=diff),
                Parameter('orders', value=orders)])


def test_changed_overlapping_reference_restarts_the_stream(ros, executor):
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor)
    x = reference(40)
    for i in range(20):
        pub.publish(itf.pack_reference(JOINTS, i, TS_NS, x[i:i + 1]))
    spin(executor, lambda: node.stream.received == 20)
    same = itf.pack_reference(JOINTS, 15, TS_NS, x[15:25])   # overlap, same
    pub.publish(same)
    spin(executor, lambda: node.stream.received == 25)
    assert node.gaps == 0
    other = itf.pack_reference(JOINTS, 20, TS_NS, 2 * x[20:30])
    pub.publish(other)                    # overlaps 20..24 with new values
    spin(executor, lambda: node.gaps == 1)
    assert node.ff.start == 20 and node.stream.received == 10


def test_one_far_future_reference_does_not_freeze(ros, executor):
    """A reference 10^6 samples ahead is refused; the stream goes on."""
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor)
    x = reference(40)
    for i in range(10):
        pub.publish(itf.pack_reference(JOINTS, i, TS_NS, x[i:i + 1]))
    spin(executor, lambda: node.stream.received == 10)
    pub.publish(itf.pack_reference(JOINTS, 10 ** 6, TS_NS, x[10:11]))
    spin(executor, lambda: node.counters['reference'] == 1)
    for i in range(10, 30):
        pub.publish(itf.pack_reference(JOINTS, i, TS_NS, x[i:i + 1]))
    spin(executor, lambda: node.stream.received == 30)
    spin(executor, lambda: all(k in values(out) for k in range(20)))
    assert node.gaps == 0
    got = values(out)
    want = ffm.feedforward(np.transpose(x[:30], (1, 0, 2)),
                           np.reshape(THETA, (2, 3)), 0.005)
    for k in range(20):
        np.testing.assert_allclose(got[k], want[:, k], rtol=1e-12,
                                   atol=1e-12 * np.abs(want).max())
    # A message carrying more samples than the window is refused too.
    big = itf.pack_reference(JOINTS, 30, TS_NS, np.repeat(x[29:30], 201, 0))
    pub.publish(big)
    spin(executor, lambda: node.counters['reference'] == 2)


def test_absurd_theta_is_refused_at_run_time(ros, executor):
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor)
    res = set_params(node, theta=[1e300] * 6)
    assert not res[0].successful and 'must lie in' in res[0].reason
    assert node.theta.reshape(-1).tolist() == THETA


JTC_TOPIC = '/joint_trajectory_controller/joint_trajectory'


def test_joint_trajectory_output_equals_the_offline_feedforward(ros,
                                                                executor):
    """The JTC output, remapped, against core: content and what JTC does."""
    ctx, _ = ros
    node, probe, out, pub = make(
        ctx, executor, jtc_output=True, jtc_window=9, jtc_stamp_offset=1e-3,
        cli_args=['--ros-args', '-r', 'joint_trajectory:=' + JTC_TOPIC])
    msgs = probe.listen(JointTrajectory, JTC_TOPIC, JTC_QOS)
    spin(executor, lambda: node.pub_jtc.get_subscription_count() >= 1)
    x = reference(61)
    # An hour ahead: no window has ended by the node's clock however long
    # the 61 rounds take.  (The reference's stamp window only bounds each
    # message against the stream's last, not against the clock.)
    k0 = time.time_ns() // TS_NS + 720_000
    for i in range(61):
        # One at a time: the topic keeps the newest 10 messages only.
        pub.publish(itf.pack_reference(JOINTS, k0 + i, TS_NS, x[i:i + 1]))
        spin(executor, lambda: node.stream.received == i + 1
             and len(msgs) == node.jtc_messages)
    # mr emits a frame of 4 samples when the sample after it arrives.
    assert node.jtc_messages == 15
    batch = ffm.feedforward(np.transpose(x, (1, 0, 2)),
                            np.reshape(THETA, (2, 3)), 0.005).T   # (K, J)
    tol = 1e-12 * np.abs(batch).max()
    newest, trajs = [], []
    for m in msgs:
        stamp, times, pos, vel, acc, eff = itf.unpack_controller_trajectory(
            m, JOINTS)
        k_first, rest = divmod(stamp - 1_000_000, TS_NS)
        assert rest == 0
        p = len(times) // 2
        i0 = k_first - k0
        want = jtc.zoh_points(x[i0:i0 + p + 1], batch[i0:i0 + p], TS_NS,
                              1000)
        np.testing.assert_array_equal(times, want.times_ns)
        np.testing.assert_allclose(eff, want.effort, rtol=0, atol=tol)
        np.testing.assert_allclose(eff[0::2], batch[i0:i0 + p], rtol=0,
                                   atol=tol)
        for got, w in ((pos, want.positions), (vel, want.velocities),
                       (acc, want.accelerations)):
            np.testing.assert_allclose(got, w, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(pos[0::2], x[i0:i0 + p, :, 0])
        newest.append(k_first + p - 1)
        assert p == min(9, newest[-1] - k0 + 1)
        trajs.append(jtc.Trajectory(stamp, times, pos, vel, acc, eff))
    assert newest == list(range(k0 + 3, k0 + 60, 4))
    assert node.diagnostic_values()['jtc_messages'] == 15
    assert node.diagnostic_values()['jtc_stale'] == 0
    # What a 1 kHz effort-only JTC makes of them, each message arriving
    # 0.3 ms after the sample 7 before its newest (as from a timer-driven
    # trajectory_node with preview 8): u_ff held, exactly.
    model = jtc.JtcModel(2, 1_000_000)
    arrivals = [(k - 7) * TS_NS + 300_000 for k in newest]
    got, want = [], []
    for i, traj in enumerate(trajs):
        assert model.receive(traj, arrivals[i])
        end = arrivals[i + 1] if i + 1 < len(trajs) else newest[-1] * TS_NS
        for t in range(arrivals[i] + 700_000, end, 1_000_000):
            if t >= k0 * TS_NS:
                got.append(model.update(t))
                want.append(batch[t // TS_NS - k0])
    assert len(got) == 5 * 59
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0,
                               atol=tol)


def test_windows_that_have_ended_are_counted_not_sent(ros, executor):
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor, jtc_output=True)
    msgs = probe.listen(JointTrajectory, 'joint_trajectory', JTC_QOS)
    spin(executor, lambda: node.pub_jtc.get_subscription_count() >= 1)
    x = reference(20)
    for i in range(20):                   # sample 7000: 35 s after 1970
        pub.publish(itf.pack_reference(JOINTS, 7000 + i, TS_NS, x[i:i + 1]))
    spin(executor, lambda: node.computed == 16)
    assert node.diagnostic_values()['jtc_stale'] == 4      # 4 mr frames
    assert node.jtc_messages == 0 and msgs == []


def test_joint_trajectory_is_off_by_default_and_checked(ros, executor):
    from ff_snap_ros.core.errors import ConfigurationError
    ctx, _ = ros
    node, probe, out, pub = make(ctx, executor)
    assert node.jtc is None
    assert 'joint_trajectory' not in FeedforwardNode.endpoints(node.params)[0]
    assert 'jtc_messages' not in node.diagnostic_values()
    for name, value, why in (('jtc_hold_end', 5e-3, 'less than ts'),
                             ('jtc_hold_end', 1.5e-9, 'whole number'),
                             ('jtc_stamp_offset', 1e-10, 'whole number')):
        with pytest.raises(ConfigurationError, match=why):
            FeedforwardNode(context=ctx, parameter_overrides=[
                Parameter('jtc_output', value=True),
                Parameter(name, value=value)])
        # The half-made node (its feedforward writers and reference reader
        # were made before the check) destroyed itself before the error
        # went on (LoopNode.__init_subclass__): nothing of it is left.
