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


"""feedback_node over real DDS: u = K (r - y) + u_ff and its input rules."""

import time

from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import control as ct
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.nodes.feedback_node import FeedbackNode
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosutil import deliver, Probe, spin, spin_for
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

pytestmark = pytest.mark.ros
TS_NS = 5_000_000
JOINTS = ['a', 'b']


def reference(k):
    ref = tr.plan_joints(2, [0.05, -0.05], 0.5, 20.0, 2000.0, 4e5,
                         scale=[1.0, 2.0], dwell=0.05, delay=0.01)
    return np.transpose(ref.evaluate(np.arange(k) * 0.005), (1, 0, 2))


def feedback_loop(ctx, executor, timeout, **params):
    """Start feedback_node and a probe that feeds it and records commands."""
    # Stamped k Ts from k = 0, as a lockstep plant stamps its samples:
    # their age on the node's clock means nothing (max_measurement_age 0).
    params = dict(dict(max_measurement_age=0.0, stamped_output=True),
                  **params)
    node = FeedbackNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('input_timeout', value=timeout)] + [
        Parameter(k, value=v) for k, v in params.items()])
    probe = Probe(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    cmds = probe.listen(JointState, 'effort_command_stamped')
    ref = probe.publisher(JointTrajectory, 'reference')
    ff = probe.publisher(JointTrajectory, 'feedforward_block')
    y = probe.publisher(JointState, 'joint_states')
    spin(executor, lambda: probe.matched('/joint_states', subscribers=1)
         and probe.matched('/feedforward_block', subscribers=1)
         and probe.matched('/reference', subscribers=1))
    return node, cmds, ref, ff, y


def holds(node, *ks):
    """Return whether the node holds r[k] and u_ff[k] of every k given."""
    return all(k in node.r and k in node.u_ff for k in ks)


def serve_sample_0(executor, node, cmds, ref, ff, y, x):
    """
    Send r, u_ff and y of sample 0; check u[0] = K e + u_ff exactly.

    y goes out once the node holds r[0] and u_ff[0]: with input_timeout 0
    it serves y[0] with whatever it holds when y[0] arrives.  Returns the
    controller K after that sample, to check later ones.
    """
    ref.publish(itf.pack_reference(JOINTS, 0, TS_NS, x))
    ff.publish(itf.pack_effort_block(JOINTS, 0, TS_NS, [[1.0, 2.0]]))
    spin(executor, lambda: holds(node, 0), 30)
    y.publish(itf.pack_joint_values(JOINTS, 0, TS_NS, [0.001, -0.002]))
    spin(executor, lambda: len(cmds) == 1)
    b, a = ct.design(ct.ControllerDesign(), 0.005)
    k = ct.Controller(b, a, 2)
    expect = k.step(x[0, :, 0] - np.array([0.001, -0.002])) + [1.0, 2.0]
    np.testing.assert_allclose(cmds[0].effort, expect, rtol=1e-15)
    return k


def test_feedback_node_rules(ros, executor):
    """Check u = K e + u_ff; a missing u_ff uses 0 (counted), no raise."""
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 0.0)
    x = reference(10)
    k = serve_sample_0(executor, node, cmds, ref, ff, y, x)
    # Sample 1 without u_ff: feedback only, counted.
    y.publish(itf.pack_joint_values(JOINTS, 1, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 2)
    assert node.late_feedforward == 1
    np.testing.assert_allclose(cmds[1].effort, k.step(x[1, :, 0]),
                               rtol=1e-15)
    # A malformed measurement is rejected; the node stays up.
    y.publish(itf.pack_joint_values(['a'], 2, TS_NS, [0.0]))
    spin(executor, lambda: node.rejected == 1)


def test_a_non_finite_command_is_held_counted_and_the_next_one_clean(
        ros, executor):
    """
    A command K e + u_ff that comes out non-finite is never sent.

    The controller is made to return NaN for one sample: the node sends
    the last command again, counts it (``non_finite`` on /diagnostics),
    keeps running, and the next sample gives K e + u_ff exactly.
    """
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 0.0)
    x = reference(10)
    k = serve_sample_0(executor, node, cmds, ref, ff, y, x)
    step = node.controller.step
    node.controller.step = lambda e: np.full(len(JOINTS), np.nan)
    ff.publish(itf.pack_effort_block(JOINTS, 1, TS_NS, [[1.0, 2.0]]))
    spin(executor, lambda: holds(node, 1))
    y.publish(itf.pack_joint_values(JOINTS, 1, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 2)
    assert node.diagnostic_values()['non_finite'] == 1
    np.testing.assert_array_equal(cmds[1].effort, cmds[0].effort)
    node.controller.step = step
    ff.publish(itf.pack_effort_block(JOINTS, 2, TS_NS, [[3.0, 4.0]]))
    spin(executor, lambda: holds(node, 2))
    y.publish(itf.pack_joint_values(JOINTS, 2, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 3)
    # The controller did not step at sample 1 (it was replaced there).
    np.testing.assert_allclose(cmds[2].effort,
                               k.step(x[2, :, 0]) + [3.0, 4.0], rtol=1e-15)
    assert node.diagnostic_values()['non_finite'] == 1


def test_feedback_drops_an_overtaken_sample(ros, executor):
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 30.0)
    ref.publish(itf.pack_reference(JOINTS, 0, TS_NS, reference(10)))
    # Sample 0 waits for u_ff[0]; y[1] overtakes it (the plant held).
    y.publish(itf.pack_joint_values(JOINTS, 0, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: node.pending is not None)
    y.publish(itf.pack_joint_values(JOINTS, 1, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: node.dropped == 1)
    ff.publish(itf.pack_effort_block(JOINTS, 1, TS_NS, [[1.0, 1.0]]))
    spin(executor, lambda: len(cmds) == 1)
    k, _ = itf.unpack_joint_values(cmds[0], JOINTS, TS_NS, 'effort')
    assert k == 1                          # never a late command for 0
    y.publish(itf.pack_joint_values(JOINTS, 1, TS_NS, [0.0, 0.0]))
    spin_for(executor, 0.3)                # a repeated y[1] is ignored
    assert len(cmds) == 1 and node.pending is None


def test_reset_mid_run_never_stalls(ros, executor):
    """After ~/reset, an input the stream has passed is not waited for."""
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 30.0)
    x = reference(30)
    ref.publish(itf.pack_reference(JOINTS, 0, TS_NS, x[:9]))
    ff.publish(itf.pack_effort_block(JOINTS, 0, TS_NS, [[0.0, 0.0]]))
    y.publish(itf.pack_joint_values(JOINTS, 0, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 1)
    node.on_reset()                      # buffered r and u_ff are gone
    # The streams go on past sample 1: r from 9 on, u_ff from 5 on.
    ref.publish(itf.pack_reference(JOINTS, 9, TS_NS, x[9:10]))
    ff.publish(itf.pack_effort_block(JOINTS, 5, TS_NS, [[0.0, 0.0]]))
    y.publish(itf.pack_joint_values(JOINTS, 1, TS_NS, [0.0, 0.0]))
    # Served at once (the wait would be 30 s), as a late reference.
    spin(executor, lambda: len(cmds) == 2, timeout=5.0)
    assert node.late_reference == 1


def test_new_plant_epoch_restarts_k_and_refuses_old_inputs(ros, executor):
    """
    The plant was reset (a new epoch): K from rest, no old r or u_ff.

    Real time (no waiting): trajectory_node and feedforward_node tag their
    own epoch until they follow the plant's new run; what they still send
    of the run before is refused, what they send for the new one is used.
    """
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 0.0)
    plant, plant2, writer = 'a1' * 6, 'b2' * 6, 'c3' * 6

    def tagged(msg, epoch):
        return itf.set_epoch(msg, epoch)
    x = reference(40)[20:]                   # mid-move: far from the start
    ref.publish(tagged(itf.pack_reference(JOINTS, 0, TS_NS, x[:9]), writer))
    for k in range(2):
        ff.publish(tagged(itf.pack_effort_block(
            JOINTS, k, TS_NS, [[1.0, 1.0]]), writer))
    spin(executor, lambda: holds(node, 0, 1), 30)
    for k in range(2):
        y.publish(tagged(itf.pack_joint_values(JOINTS, k, TS_NS,
                                               [0.0, 0.0]), plant))
        spin(executor, lambda k=k: len(cmds) == k + 1)
    # The plant's new run: K restarts, the buffered r and u_ff are gone.
    y.publish(tagged(itf.pack_joint_values(JOINTS, 2, TS_NS, [0.0, 0.0]),
                     plant2))
    spin(executor, lambda: len(cmds) == 3)
    assert node.epoch_changes['measurement'] == 1
    np.testing.assert_array_equal(cmds[2].effort, [0.0, 0.0])
    # The old streams' rest is refused ...
    rejected = node.rejected
    ref.publish(tagged(itf.pack_reference(JOINTS, 9, TS_NS, x[9:12]), writer))
    ff.publish(tagged(itf.pack_effort_block(
        JOINTS, 3, TS_NS, [[1.0, 1.0]]), writer))
    spin(executor, lambda: node.rejected == rejected + 2)
    assert not node.r and not node.u_ff
    # ... the new run's is used, by a K from rest.
    rest = np.zeros((10, 2, 5))
    ref.publish(tagged(itf.pack_reference(JOINTS, 3, TS_NS, rest), plant2))
    ff.publish(tagged(itf.pack_effort_block(
        JOINTS, 3, TS_NS, [[0.5, 0.5]]), plant2))
    spin(executor, lambda: holds(node, 3), 30)
    y.publish(tagged(itf.pack_joint_values(JOINTS, 3, TS_NS, [0.001, 0.0]),
                     plant2))
    spin(executor, lambda: len(cmds) == 4)
    b, a = ct.design(ct.ControllerDesign(), 0.005)
    fresh = ct.Controller(b, a, 2)
    np.testing.assert_allclose(
        cmds[3].effort, fresh.step(np.array([-0.001, 0.0])) + 0.5,
        rtol=1e-15)


def test_one_far_future_measurement_does_not_freeze(ros, executor):
    """A y stamped 10^6 samples ahead is refused; later samples are served."""
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 0.0)
    x = reference(30)
    ref.publish(itf.pack_reference(JOINTS, 0, TS_NS, x[:20]))
    y.publish(itf.pack_joint_values(JOINTS, 0, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 1)
    y.publish(itf.pack_joint_values(JOINTS, 10 ** 6, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: node.counters['measurement'] == 1)
    for k in (1, 2, 3):
        y.publish(itf.pack_joint_values(JOINTS, k, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 4)
    got = [itf.unpack_joint_values(m, JOINTS, TS_NS, 'effort')[0]
           for m in cmds]
    assert got == [0, 1, 2, 3]
    y.publish(itf.pack_joint_values(JOINTS, 2, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: node.counters['measurement'] == 2)   # old: told


def test_huge_values_are_refused_and_never_reach_the_state(ros, executor):
    """Refuse y = 1e300 and u_ff = 1e300; K's state stays clean."""
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 0.0)
    x = reference(10)
    ref.publish(itf.pack_reference(JOINTS, 0, TS_NS, x))
    ff.publish(itf.pack_effort_block(JOINTS, 0, TS_NS, [[1e300, 0.0]]))
    spin(executor, lambda: node.counters['feedforward'] == 1)
    y.publish(itf.pack_joint_values(JOINTS, 0, TS_NS, [1e300, 0.0]))
    spin(executor, lambda: node.counters['measurement'] == 1)
    for k in (0, 1, 2):
        ff.publish(itf.pack_effort_block(JOINTS, k, TS_NS, [[0.0, 0.0]]))
        y.publish(itf.pack_joint_values(JOINTS, k, TS_NS, [0.001, 0.0]))
    spin(executor, lambda: len(cmds) == 3)
    b, a = ct.design(ct.ControllerDesign(), 0.005)
    k_ref = ct.Controller(b, a, 2)
    for k in range(3):
        want = k_ref.step(x[k, :, 0] - np.array([0.001, 0.0]))
        np.testing.assert_allclose(cmds[k].effort, want, rtol=1e-15)


def real_time_feedback(ctx):
    """Return feedback_node as in real time: no u_ff, measurements <= 10 ms old."""
    return FeedbackNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('use_feedforward', value=False),
        Parameter('max_measurement_age', value=0.010),
        Parameter('stamp_window', value=20000),
        Parameter('stamped_output', value=True)])


def test_a_stale_measurement_is_skipped_in_real_time(ros, executor):
    """max_measurement_age: an old y[k] is counted, a fresh one served."""
    ctx, _ = ros
    node = real_time_feedback(ctx)
    probe = Probe(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    cmds = probe.listen(JointState, 'effort_command_stamped')
    ref = probe.publisher(JointTrajectory, 'reference')
    y = probe.publisher(JointState, 'joint_states')
    spin(executor, lambda: probe.matched('/joint_states', subscribers=1)
         and probe.matched('/reference', subscribers=1))
    old = node.get_clock().now().nanoseconds // TS_NS - 20   # 0.1 s old
    y.publish(itf.pack_joint_values(JOINTS, old, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: node.stale == 1)
    assert cmds == [] and node.deadlines.missed >= 1
    # Fresh: stamped 30 s ahead (within the 100 s stamp window), so it is
    # still fresh when it arrives however slow the machine.
    fresh = old + 20 + 6000
    ref.publish(itf.pack_reference(JOINTS, fresh, TS_NS, reference(3)))
    spin(executor, lambda: fresh in node.r, 30)
    y.publish(itf.pack_joint_values(JOINTS, fresh, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 1)
    assert itf.unpack_joint_values(cmds[0], JOINTS, TS_NS, 'effort')[0] == \
        fresh
    assert node.diagnostic_values()['stale'] == 1


def test_a_flood_of_stale_measurements_logs_once_a_second(ros):
    """
    Throttled warnings cost a clock reading, not a log call, per sample.

    500 stale measurements (an overloaded loop warns per sample): each is
    counted, but the warning is formatted and logged at most once a
    second, and never through rclpy's own throttle, which looks up the
    caller's source line on every call.
    """
    ctx, _ = ros
    node = real_time_feedback(ctx)
    logged = []

    class Logger:
        def warn(self, text, **kw):
            assert not kw, 'rclpy throttle used: %r' % kw
            logged.append(text)

    node.get_logger = Logger
    old = node.get_clock().now().nanoseconds // TS_NS - 1000   # 5 s old
    t0 = time.monotonic()
    for i in range(500):
        deliver(node, 'joint_states',
                itf.pack_joint_values(JOINTS, old + i, TS_NS, [0.0, 0.0]))
    elapsed = time.monotonic() - t0
    assert node.stale == 500
    assert 1 <= len(logged) <= 1 + elapsed
    assert logged[0].startswith('measurement %d is ' % old)
    node.destroy_node()


def test_bytes_that_are_no_message_are_counted_and_lose_nothing(ros,
                                                                executor):
    """
    The raw (bytes) inputs: garbage on each is rejected, then served.

    Truncated CDR, a wrong encapsulation and a sequence count beyond the
    bytes, on the measurement, the reference and u_ff: each is counted
    under its input, the node keeps running, and clean samples afterwards
    give exactly K e + u_ff.
    """
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 0.0)
    good = itf.wire_joint_values(JOINTS, 0, TS_NS, [0.0, 0.0])
    bad = [good[:17], b'\x00\x07\x00\x00' + good[4:],
           b'\x00\x01\x00\x00' + bytes(12) + b'\xff\xff\xff\x7f']
    for pub in (y, ref, ff):
        for data in bad:
            pub.publish(data)
    spin(executor, lambda: sum(node.counters[w] for w in (
        'measurement', 'reference', 'feedforward')) == 9)
    assert {w: node.counters[w] for w in ('measurement', 'reference',
                                          'feedforward')} == \
        {'measurement': 3, 'reference': 3, 'feedforward': 3}
    assert cmds == [] and node.pending is None
    serve_sample_0(executor, node, cmds, ref, ff, y, reference(2))


def test_values_subscription_fast_path_gives_what_the_full_path_gives(ros):
    """
    A per-sample JointState input: the fast path equals full validation.

    ``create_values_subscription`` (what feedback_node and trajectory_node
    read y[k] and u_ff[k] with) reads a stream's messages where their
    stamp and values lie once it knows the stream's layout.  Each message
    below reaches the callback with what ``unpack_joint_values`` and
    ``epoch_of`` say of it, or is rejected as they would reject it; the
    fast path is taken exactly where the layout is the one learnt.
    """
    ctx, _ = ros
    node = FeedbackNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('max_measurement_age', value=0.0)])
    try:
        got = []
        node.create_values_subscription(
            'probe_values', lambda k, v, e, view: got.append(
                (k, v, e, view is None)), 10, 'probe')

        def js(k, values, frame='ab' * 6, names=JOINTS, velocity=()):
            msg = itf.pack_joint_values(list(names), k, TS_NS, values)
            msg.header.frame_id = frame
            msg.velocity = list(velocity)
            return msg
        cases = [  # message, taken on the fast path?
            (js(7, [0.1, 0.2]), False),            # learns the layout
            (js(8, [0.3, -0.4]), True),
            (js(9, [0.5, 0.6], names=['b', 'a']), False),   # permuted
            (js(10, [np.nan, 0.6]), None),        # rejected: not finite
            (js(11, [0.7, 0.8]), True),
            (js(-3, [0.7, 0.8]), True),            # negative, on the grid
            (js(12, [0.9, 1.0], frame='cd' * 6), False),    # a new epoch
            (js(13, [1.1, 1.2], frame='cd' * 6), True),
            (js(14, [1.3, 1.4], frame='ab' * 6), False),    # the old one
            (js(15, [1.5, 1.6], frame='base_link'), False),
            (js(16, [1.7, 1.8], frame='base_link'), True),
            (js(17, [1.9, 2.0], velocity=[0.0, 0.0]), False),  # a robot's
            (js(18, [2.1, 2.2], velocity=[0.0, 0.0]), False),  # never learnt
        ]
        off_grid = js(19, [1.0, 1.0])
        off_grid.header.stamp.nanosec += 1
        cases.append((off_grid, None))
        cases.append((js(20, [1.0, 1.0], names=['a']), None))   # a joint less
        for msg, fast in cases:
            n, rejected = len(got), node.rejected
            deliver(node, 'probe_values', msg)
            if fast is None:
                assert len(got) == n and node.rejected == rejected + 1
                continue
            k, vals = itf.unpack_joint_values(msg, JOINTS, TS_NS)
            assert len(got) == n + 1
            gk, gv, ge, gfast = got[-1]
            assert gk == k and ge == itf.epoch_of(msg) and gfast == fast
            assert gv.dtype == float and gv.shape == (2,)
            np.testing.assert_array_equal(gv, vals)
    finally:
        node.destroy_node()


def diagnostic_values(node):
    """Return the node's /diagnostics values, as strings by key."""
    return {v.key: v.value for v in node.diagnostic_status().values}


@pytest.mark.parametrize('lockstep', [True, False])
def test_a_late_feedforward_is_waited_for_in_lockstep_only(
        ros, executor, lockstep):
    """
    u_ff[2] is refused (1e300); the good value follows 1.5 s later.

    Lockstep (max_measurement_age 0), input_timeout 0.3 s: no wall-clock
    timeout may change a value, so the node waits, says so (a warning,
    ``lockstep_waiting.inputs`` = 2 on /diagnostics with the seconds so
    far) and serves sample 2 with the good u_ff when it comes: every
    command equals the undisturbed run's exactly.  Real time keeps its
    fallback: after 0.3 s sample 2 gets feedback only (counted), and the
    good value, then old, is refused.
    """
    ctx, _ = ros
    now_k = time.time_ns() // TS_NS + 6000       # fresh for 30 s
    k0 = 0 if lockstep else now_k
    node, cmds, ref, ff, y = feedback_loop(
        ctx, executor, 0.3, stamp_window=20000,
        max_measurement_age=0.0 if lockstep else 100.0)
    assert node.in_lockstep() == lockstep
    x = reference(6)
    ref.publish(itf.pack_reference(JOINTS, k0, TS_NS, x))
    spin(executor, lambda: k0 + 5 in node.r, 30)
    rng = np.random.default_rng(7)
    u_ff, ys = rng.normal(size=(5, 2)), 1e-3 * rng.normal(size=(5, 2))
    for k in range(5):
        if k == 2:
            ff.publish(itf.pack_effort_block(JOINTS, k0 + k, TS_NS,
                                             [[1e300, 0.0]]))
            spin(executor, lambda: node.counters['feedforward'] == 1)
        else:
            ff.publish(itf.pack_effort_block(JOINTS, k0 + k, TS_NS,
                                             [u_ff[k]]))
            spin(executor, lambda k=k: k0 + k in node.u_ff)
        y.publish(itf.pack_joint_values(JOINTS, k0 + k, TS_NS, ys[k]))
        if k == 2:
            spin_for(executor, 1.5)
            values = diagnostic_values(node)
            if lockstep:
                assert len(cmds) == 2 and node.pending is not None
                assert values['lockstep_waiting.inputs'] == str(k0 + 2)
                assert float(values['lockstep_waiting_s.inputs']) >= 1.0
            ff.publish(itf.pack_effort_block(JOINTS, k0 + k, TS_NS,
                                             [u_ff[k]]))
        spin(executor, lambda k=k: len(cmds) == k + 1)
    b, a = ct.design(ct.ControllerDesign(), 0.005)
    k_ref = ct.Controller(b, a, 2)
    for k in range(5):
        late = k == 2 and not lockstep
        want = k_ref.step(x[k, :, 0] - ys[k]) + (0.0 if late else u_ff[k])
        np.testing.assert_array_equal(cmds[k].effort, want)
    values = diagnostic_values(node)
    if lockstep:
        assert values['lockstep_waiting.inputs'] == '-1'
        assert values['wait_failures.inputs'] == '0'
    else:
        assert 'lockstep_waiting.inputs' not in values
    assert node.late_feedforward == (0 if lockstep else 1)
    spin(executor, lambda: node.counters['feedforward'] == (
        1 if lockstep else 2))          # real time: the good one, old


def test_a_lockstep_input_missing_past_the_limit_fails_loudly(ros,
                                                              executor):
    """
    u_ff[1] never comes: after lockstep_wait_limit, an ERROR, the run marked.

    The sample is served as in real time (feedback only), counted
    (``wait_failures.inputs``), and the node's /diagnostics report says,
    at level ERROR, that the run is incomplete.
    """
    ctx, _ = ros
    node, cmds, ref, ff, y = feedback_loop(ctx, executor, 0.1,
                                           lockstep_wait_limit=0.5)
    errors = []
    logger = node.get_logger()

    class Logger:
        def __getattr__(self, name):
            return getattr(logger, name)

        def error(self, text, **kw):
            errors.append(text)
            return logger.error(text, **kw)
    node.get_logger = Logger
    serve_sample_0(executor, node, cmds, ref, ff, y, reference(10))
    y.publish(itf.pack_joint_values(JOINTS, 1, TS_NS, [0.0, 0.0]))
    spin(executor, lambda: len(cmds) == 2)
    status = node.diagnostic_status()
    values = {v.key: v.value for v in status.values}
    assert values['wait_failures.inputs'] == '1'
    assert status.level == bytes([2])               # ERROR
    assert status.message.startswith('run incomplete: 1 lockstep input')
    assert len(errors) == 1 and 'given up on' in errors[0]
    assert 'lockstep inputs given up on 1' in node.shutdown_summary()
