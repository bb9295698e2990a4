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

from ff_snap_ros import interfaces as itf
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.nodes.feedforward_node import FeedforwardNode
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


def make(ctx, executor, **params):
    p = dict(joints=JOINTS, theta=THETA, timed_output=False)
    p.update(params)
    node = FeedforwardNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in p.items()])
    probe = Probe(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    out = probe.listen(JointState, 'feedforward_stamped')
    pub = probe.publisher(JointTrajectory, 'reference')
    spin(executor, lambda: probe.matched('/reference', subscribers=1)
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
    batch = ffm.feedforward(np.transpose(x, (1, 0, 2)),
                            np.reshape(THETA, (2, 3)), 0.005,
                            differentiator=diff)
    ks = sorted(got)
    assert ks[0] == k0
    np.testing.assert_allclose(np.array([got[k] for k in ks]).T,
                               batch[:, :len(ks)], rtol=0,
                               atol=1e-12 * np.abs(batch).max())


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
