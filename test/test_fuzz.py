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
The fuzz matrix: every input of every node against every bad-input class.

For each input topic of each node (``endpoints(params)`` of the node
classes; :func:`test_the_matrix_covers_every_input` keeps the two in
step), one table of cases: a row per class of bad input, each class
either present or listed in :data:`NOT_APPLICABLE` with the reason.

Each input test runs the node twice in one process, on one executor:
``/fuzz/<node>`` and ``/clean/<node>``.  A probe node feeds both the same
clean stream, sample by sample; before each sample the fuzz twin alone
gets one case.  A bad case must be rejected with a reason (the reason is
checked) and counted under ``rejected.<what>`` (checked in the node's
counters and in its ``/diagnostics`` status); a valid variant (reordered
joint names, a goal's ignored stamp) replaces the clean message for the
fuzz twin and must be accepted.  After the whole table and a clean tail,
the fuzz twin's outputs must equal the clean twin's bitwise: the bad
inputs left no trace.  A burst is 10 000 messages, paced in chunks below
the reader's queue depth so that every one reaches the node and is
counted.  The plant with topic-based hardware runs in real time, where
arrival instants differ run to run: there the input events it accepted
(which alone determine a real-time run's numbers) must be exactly the
clean commands.

The parameters: for every node, wrong types, NaN, read-only parameters,
undeclared names and absurd values (1e300, negative periods, huge lists)
through the node's ``set_parameters`` service, as ``ros2 param set``
calls it: each refused with a reason, the value unchanged, the node still
serving.
"""

import copy
import json
import math
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.nodes.common import DATA_QOS, GOAL_QOS, spin_until
from ff_snap_ros.nodes.feedback_node import FeedbackNode
from ff_snap_ros.nodes.feedforward_node import FeedforwardNode
from ff_snap_ros.nodes.logger_node import LoggerNode
from ff_snap_ros.nodes.plant_simulator_node import HARDWARE_COMMAND_QOS, PlantSimulatorNode
from ff_snap_ros.nodes.trajectory_node import TrajectoryNode
from ff_snap_ros.recording.reader import read_messages
from ff_snap_ros.wire import layouts as itf
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosutil import Probe
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = pytest.mark.ros

# The fine-grid inputs are fuzzed field by field in the self-describing
# layout, one period a message; the compact layout's checks are
# test_interfaces.py::test_compact_fine_validation (and the logger's
# test_in_process_records_error_and_flushes sends it a broken one).
PER_PERIOD = dict(fine_layout='trajectory', fine_batch=1)
TS_NS, H_NS, N = 5_000_000, 250_000, 20
JOINTS = ['a', 'b']
NS = ('fuzz', 'clean')
NAN, INF = float('nan'), float('inf')
BURST = 10_000
WARM = 12            # clean samples before the first case
TAIL = 4             # clean samples after the last case
FAR = 10 ** 6        # samples ahead: far beyond stamp_window (200)
AT_2_31_S = (2 ** 31 - 1) * 10 ** 9 // TS_NS   # the last second an int32 holds
WAIT = 5.0           # [s] for anything that should happen


def _plan():
    ref = tr.plan_joints(2, [0.02, -0.02], 0.5, 20.0, 2000.0, 4e5,
                         scale=[1.0, -2.0], dwell=0.02, delay=0.01)
    return np.transpose(ref.evaluate(np.arange(400) * TS_NS * 1e-9),
                        (1, 0, 2))


STATES = _plan()                    # (K, J, 5): r ... r'''' per sample


def y_of(k):
    """Return a measurement y[k] (an arbitrary smooth signal)."""
    return np.array([1e-3 * math.sin(0.1 * k), -2e-3 * math.cos(0.07 * k)])


def u_of(k):
    """Return an effort for sample k."""
    return np.array([0.3 * math.sin(0.13 * k), -0.2 * math.cos(0.05 * k)])


# -- the cases ---------------------------------------------------------------


class Case:
    """
    One row: ``build(driver, topic, k)`` returns the messages of the case.

    ``reason`` is a substring of the rejection reason of every message;
    None marks a valid variant, which replaces the clean message of
    sample k for the fuzz twin and must be accepted.
    """

    def __init__(self, name, build, reason):
        self.name, self.build, self.reason = name, build, reason

    def __repr__(self):
        """Return the name, for pytest ids and messages."""
        return self.name


def edit(fn):
    """Return a builder: a corrupted copy of the clean message of k."""
    def build(d, topic, k):
        msg = copy.deepcopy(d.message(topic, k))
        fn(msg, k)
        return [msg]
    return build


def times(n, fn):
    """Return a builder sending ``n`` copies of ``edit(fn)``'s message."""
    one = edit(fn)
    return lambda d, topic, k: one(d, topic, k) * n


def replay(back):
    """Return a builder: the clean message of sample k - back, again."""
    return lambda d, topic, k: [copy.deepcopy(d.message(topic, k - back))]


def at(index):
    """Return an edit putting the header stamp at sample ``index(k)``."""
    def fn(msg, k):
        msg.header.stamp = itf.to_time(index(k) * TS_NS)
    return fn


def nudge(msg, k):
    """Move the header stamp 1 ns off the grid."""
    msg.header.stamp = itf.to_time(itf.stamp_ns(msg.header.stamp) + 1)


def put(field, i, value):
    """Return an edit setting ``msg.<field>[i]`` (JointState)."""
    def fn(msg, k):
        vals = list(getattr(msg, field))
        vals[i] = value
        setattr(msg, field, vals)
    return fn


def names(new, field=None, extra=()):
    """Return an edit renaming the joints (and extending ``field``)."""
    def fn(msg, k):
        if hasattr(msg, 'joint_names'):
            msg.joint_names = list(new)
            for pt in msg.points:
                pt.positions = list(pt.positions) + list(extra)
        else:
            msg.name = list(new)
            if field is not None:
                setattr(msg, field, list(getattr(msg, field)) + list(extra))
    return fn


def reversed_joint_state(msg, k):
    """Reverse the names and every per-joint field (a valid reorder)."""
    msg.name = msg.name[::-1]
    for field in ('position', 'velocity', 'effort'):
        setattr(msg, field, list(getattr(msg, field))[::-1])


def reversed_trajectory(msg, k):
    """Reverse joint_names and every per-joint field of every point."""
    j = len(msg.joint_names)
    msg.joint_names = msg.joint_names[::-1]
    for pt in msg.points:
        for field in ('positions', 'velocities', 'accelerations'):
            setattr(pt, field, list(getattr(pt, field))[::-1])
        eff = list(pt.effort)
        if len(eff) == 2 * j:            # reference: jerk, then snap
            pt.effort = eff[:j][::-1] + eff[j:][::-1]
        else:
            pt.effort = eff[::-1]


def point(field, i, value, p=0):
    """Return an edit setting ``points[p].<field>[i]`` (JointTrajectory)."""
    def fn(msg, k):
        pt = msg.points[p]
        vals = list(getattr(pt, field))
        vals[i] = value
        setattr(pt, field, vals)
    return fn


def truncate(field, n, p=0):
    """Return an edit keeping ``n`` values of ``points[p].<field>``."""
    def fn(msg, k):
        setattr(msg.points[p], field, list(getattr(msg.points[p],
                                                   field))[:n])
    return fn


def point_time(ns, p=0):
    """Return an edit setting ``points[p].time_from_start`` [ns]."""
    def fn(msg, k):
        msg.points[p].time_from_start.sec = ns // 10 ** 9
        msg.points[p].time_from_start.nanosec = ns % 10 ** 9
    return fn


def joint_state_cases(field, old='repeated or old', huge='beyond',
                      back=5):
    """Return the rows for a stamped JointState input (``field``)."""
    return [
        Case('nan', edit(put(field, 0, NAN)), 'non-finite'),
        Case('inf', edit(put(field, 1, -INF)), 'non-finite'),
        Case('wrong_length', edit(truncate_js(field)), 'expected 2'),
        Case('empty', edit(empty_js(field)), 'do not match'),
        Case('unknown_name', edit(names(['a', 'zz'])), "unknown: ['zz']"),
        Case('duplicate_name', edit(names(['a', 'b', 'a'], field, [0.0])),
             'do not match'),
        Case('reordered_names', edit(reversed_joint_state), None),
        Case('off_grid_stamp', edit(nudge), 'not on the'),
        Case('backward_stamp', edit(at(lambda k: k - back)), old),
        Case('duplicate_stamp', replay(1), old),
        Case('far_future_stamp', edit(at(lambda k: k + FAR)),
             'samples from the stream'),
        Case('stamp_2^31_s', edit(at(lambda k: AT_2_31_S)),
             'samples from the stream'),
        Case('far_future_x3', times(3, at(lambda k: k + FAR)),
             'samples from the stream'),
        Case('1e300', edit(put(field, 1, 1e300)), huge),
        Case('burst_10000', times(BURST, put(field, 0, NAN)), 'non-finite'),
    ]


def truncate_js(field):
    """Return an edit leaving one value in ``field`` for two names."""
    def fn(msg, k):
        setattr(msg, field, list(getattr(msg, field))[:1])
    return fn


def empty_js(field):
    """Return an edit emptying the names and ``field``."""
    def fn(msg, k):
        msg.name = []
        setattr(msg, field, [])
    return fn


def trajectory_cases(back, empty):
    """Return the rows every JointTrajectory input shares: names, stamps."""
    return [
        Case('empty_points', edit(lambda m, k: setattr(m, 'points', [])),
             empty),
        Case('empty_names', edit(names([])), 'do not match'),
        Case('unknown_name', edit(names(['a', 'zz'])), "unknown: ['zz']"),
        Case('duplicate_name', edit(names(['a', 'a'])), 'do not match'),
        Case('reordered_names', edit(reversed_trajectory), None),
        Case('off_grid_stamp', edit(nudge), 'not on the'),
        Case('off_grid_point', edit(point_time(1)), 'time_from_start'),
        Case('backward_stamp', edit(at(lambda k: k - back)),
             'repeated or old'),
        Case('duplicate_stamp', replay(1), 'repeated or old'),
        Case('far_future_stamp', edit(at(lambda k: k + FAR)),
             'samples from the stream'),
        Case('stamp_2^31_s', edit(at(lambda k: AT_2_31_S)),
             'samples from the stream'),
        Case('far_future_x3', times(3, at(lambda k: k + FAR)),
             'samples from the stream'),
    ]


def reference_cases(back, huge='beyond'):
    """Return the rows for a ``reference`` input (samples with preview)."""
    return [
        Case('nan', edit(point('positions', 0, NAN)), 'non-finite'),
        Case('inf', edit(point('effort', 3, INF)), 'non-finite'),
        Case('wrong_length', edit(truncate('positions', 1)),
             'expected 2 positions'),
        Case('wrong_length_effort', edit(truncate('effort', 2)),
             'expected 2 positions'),
    ] + trajectory_cases(back, 'no points') + [
        Case('too_many_samples', edit(lambda m, k: setattr(
            m, 'points', many_points(m, 201))), 'samples in one message'),
        Case('1e300', edit(point('positions', 1, 1e300)), huge),
        Case('1e300_snap', edit(point('effort', 2, 1e300)), huge),
        Case('burst_10000', times(BURST, point('positions', 0, NAN)),
             'non-finite'),
    ]


def block_cases(back=5):
    """Return the rows for an effort block input (u_ff or u)."""
    return [
        Case('nan', edit(point('effort', 0, NAN)), 'non-finite'),
        Case('inf', edit(point('effort', 1, -INF)), 'non-finite'),
        Case('wrong_length', edit(truncate('effort', 1)),
             'expected 2 effort'),
        Case('wrong_length_positions', edit(lambda m, k: setattr(
            m.points[0], 'positions', [0.0, 0.0])), 'no positions'),
    ] + trajectory_cases(back, 'at least one') + [
        Case('too_many_samples', edit(lambda m, k: setattr(
            m, 'points', many_points(m, 201))), 'at most 200'),
        Case('1e300', edit(point('effort', 1, 1e300)), 'beyond'),
        Case('burst_10000', times(BURST, point('effort', 0, NAN)),
             'non-finite'),
    ]


def many_points(msg, n):
    """Return ``n`` copies of the first point, on the grid."""
    out = []
    for p in range(n):
        pt = copy.deepcopy(msg.points[0])
        pt.time_from_start.sec = p * TS_NS // 10 ** 9
        pt.time_from_start.nanosec = p * TS_NS % 10 ** 9
        out.append(pt)
    return out


def fine_cases(derivatives):
    """Return the rows for a fine-grid input (the logger's)."""
    rows = [
        Case('nan', edit(point('positions', 0, NAN, p=7)), 'non-finite'),
        Case('inf', edit(point('positions', 1, INF, p=19)), 'non-finite'),
        Case('wrong_length', edit(truncate('positions', 1, p=3)),
             'expected 2 positions'),
        Case('missing_points', edit(lambda m, k: m.points.pop()),
             'multiple of 20 points'),
        Case('empty_points', edit(lambda m, k: setattr(m, 'points', [])),
             'at least one period'),
        Case('empty_names', edit(names([])), 'do not match'),
        Case('unknown_name', edit(names(['a', 'zz'])), "unknown: ['zz']"),
        Case('duplicate_name', edit(names(['a', 'a'])), 'do not match'),
        Case('reordered_names', edit(reversed_trajectory), None),
        Case('off_grid_stamp', edit(nudge), 'not on the'),
        Case('off_grid_point', edit(point_time(H_NS + 1, p=1)),
             'time_from_start'),
        Case('backward_stamp', edit(at(lambda k: k - 5)), 'repeated or old'),
        Case('duplicate_stamp', replay(1), 'repeated or old'),
        Case('far_future_stamp', edit(at(lambda k: k + FAR)),
             'samples from the stream'),
        Case('stamp_2^31_s', edit(at(lambda k: AT_2_31_S)),
             'samples from the stream'),
        Case('far_future_x3', times(3, at(lambda k: k + FAR)),
             'samples from the stream'),
        Case('1e300', edit(point('positions', 1, 1e300, p=5)), 'beyond'),
        Case('burst_10000', times(BURST, point('positions', 0, NAN)),
             'non-finite'),
    ]
    if derivatives == 3:
        rows[1:1] = [Case('nan_velocity', edit(point('velocities', 0, NAN)),
                          'non-finite'),
                     Case('inf_acceleration',
                          edit(point('accelerations', 1, -INF, p=2)),
                          'non-finite')]
    return rows


def command_cases():
    """Return the rows for the plant's Float64MultiArray command."""
    def data(values):
        return edit(lambda m, k: setattr(m, 'data', values))
    return [
        Case('nan', data([NAN, 0.0]), 'non-finite'),
        Case('inf', data([0.0, INF]), 'non-finite'),
        Case('wrong_length', data([0.1]), 'must have 2 values'),
        Case('too_long', data([0.1, 0.2, 0.3]), 'must have 2 values'),
        Case('empty', data([]), 'must have 2 values'),
        Case('1e300', data([1e300, 0.0]), 'beyond'),
        Case('burst_10000', lambda d, t, k: [itf.pack_command([NAN, 0.0])]
             * BURST, 'non-finite'),
    ]


def hardware_command_cases():
    """Return the rows for topic-based hardware commands (arrival stamps)."""
    def shift(ns):
        def fn(msg, k):
            msg.header.stamp = itf.to_time(itf.stamp_ns(msg.header.stamp)
                                           + ns)
        return fn

    def also(field):
        return lambda m, k: setattr(m, field, [0.0, 0.0])
    return [
        Case('nan', edit(put('effort', 0, NAN)), 'non-finite'),
        Case('inf', edit(put('effort', 1, INF)), 'non-finite'),
        Case('wrong_length', edit(truncate_js('effort')),
             'expected 2 effort'),
        Case('empty', edit(empty_js('effort')), 'do not match'),
        Case('unknown_name', edit(names(['a', 'zz'])), "unknown: ['zz']"),
        Case('duplicate_name', edit(names(['a', 'b', 'a'], 'effort',
                                          [0.0])), 'do not match'),
        Case('reordered_names', edit(reversed_joint_state), None),
        Case('position_command', edit(also('position')),
             'only effort commands'),
        Case('velocity_command', edit(also('velocity')),
             'only effort commands'),
        Case('backward_stamp', replay_shifted(-10 ** 6), 'out of order'),
        Case('duplicate_stamp', replay_shifted(0), 'repeated command'),
        Case('far_future_stamp', edit(shift(FAR * TS_NS)),
             'not the same clock'),
        Case('stamp_2^31_s', edit(lambda m, k: setattr(
            m.header, 'stamp', itf.to_time((2 ** 31 - 1) * 10 ** 9))),
            'not the same clock'),
        Case('far_future_x3', times(3, shift(FAR * TS_NS)),
             'not the same clock'),
        Case('1e300', edit(put('effort', 1, 1e300)), 'beyond'),
        Case('burst_10000', times(BURST, put('effort', 0, NAN)),
             'non-finite'),
    ]


def replay_shifted(ns):
    """Return a builder: the last accepted command, its stamp moved."""
    def build(d, topic, k):
        msg = copy.deepcopy(d.sent[topic])
        msg.header.stamp = itf.to_time(itf.stamp_ns(msg.header.stamp) + ns)
        return [msg]
    return build


def goal_cases():
    """Return the rows for runtime goals (trajectory_node ``goal``)."""
    def positions(values, p=0):
        return edit(lambda m, k: setattr(m.points[p], 'positions', values))
    return [
        Case('nan', positions([NAN, 0.0]), 'non-finite'),
        Case('inf', positions([0.0, -INF]), 'non-finite'),
        Case('wrong_length', positions([0.01]), '1 positions for 2'),
        Case('empty_names', edit(names([])), 'no joints'),
        Case('empty_points', edit(lambda m, k: setattr(m, 'points', [])),
             'no points'),
        Case('unknown_name', edit(names(['a', 'zz'])), 'unknown joints'),
        Case('duplicate_name', edit(names(['a', 'a'])), 'twice'),
        Case('reordered_names', edit(reversed_trajectory), None),
        # header.stamp is ignored by design (docs/interfaces.md): a goal
        # takes effect as soon as it can, whatever its stamp.
        Case('off_grid_stamp', edit(lambda m, k: setattr(
            m.header, 'stamp', itf.to_time(12345))), None),
        Case('backward_stamp', edit(at(lambda k: k - 100)), None),
        Case('far_future_stamp', edit(at(lambda k: k + FAR)), None),
        Case('duplicate_id', lambda d, t, k: [d.goal(k, goal_id=d.used_id)],
             'already used'),
        Case('negative_time', edit(point_time(-TS_NS)), 'negative'),
        Case('far_future_arrival', edit(point_time(10 ** 18)), 'at most'),
        Case('too_many_points', lambda d, t, k: [d.goal(k, points=1001)],
             'at most 1000'),
        # Beyond the planner's DOMAIN: refused before any planning (it was
        # planned, then refused as lasting too long).
        Case('1e300', positions([1e300, 0.0]), 'no plan for distance'),
        Case('burst_10000', times(BURST, lambda m, k: setattr(
            m.points[0], 'positions', [NAN, 0.0])), 'non-finite'),
    ]


#: The classes each input is checked against (a row, or a reason below).
CLASSES = ('nan', 'inf', 'wrong_length', 'empty', 'unknown_name',
           'duplicate_name', 'reordered_names', 'off_grid_stamp',
           'backward_stamp', 'duplicate_stamp', 'far_future_stamp', '1e300',
           'burst_10000')

#: (node, input, class): why the class does not apply to that input.
NO_STAMP = 'Float64MultiArray has no stamp: lockstep takes the first valid ' \
    'command after y[k] as u[k]'
NO_NAMES = 'Float64MultiArray has no names: one value per joint, in order'
NOT_APPLICABLE = {
    ('plant', 'effort_command', c): NO_STAMP for c in (
        'off_grid_stamp', 'backward_stamp', 'duplicate_stamp',
        'far_future_stamp')}
NOT_APPLICABLE.update({
    ('plant', 'effort_command', c): NO_NAMES for c in (
        'unknown_name', 'duplicate_name', 'reordered_names')})
NOT_APPLICABLE.update({
    ('plant', '/robot_joint_commands', 'off_grid_stamp'):
        'topic-based commands carry the sender\'s now(): not on the grid '
        'by design, checked against their arrival',
    ('trajectory', 'goal', 'duplicate_stamp'):
        'header.stamp is ignored (the three other stamp rows check that it '
        'changes nothing); a duplicate goal is its id: duplicate_id',
})

#: The rows per (node, input).
TABLES = {
    ('feedback', 'joint_states'): joint_state_cases('position'),
    ('feedback', 'reference'): reference_cases(back=10),
    ('feedback', 'feedforward_block'): block_cases(),
    ('feedforward', 'actuation_reference'): reference_cases(back=5),
    ('plant', 'effort_command'): command_cases(),
    ('plant', '/robot_joint_commands'): hardware_command_cases(),
    # trajectory_node reads only the stamp of a measurement (the lockstep
    # handshake): a huge value is a valid message to it and changes nothing.
    ('trajectory', 'joint_states'): joint_state_cases('position', huge=None),
    ('trajectory', 'goal'): goal_cases(),
    ('logger', 'reference_fine'): fine_cases(3),
    ('logger', 'output_fine'): fine_cases(1),
    ('logger', 'joint_states'): joint_state_cases('position'),
    ('logger', 'feedforward_block'): block_cases(),
    ('logger', 'effort_command_block'): block_cases(),
}


# -- the twins -----------------------------------------------------------------


class Twin:
    """One node class twice on one executor, and the probe feeding both."""

    def __init__(self, ctx, executor, cls, params, namespaces=NS):
        self.executor = executor
        self.probe = Probe(ctx, name='fuzz_probe')
        executor.add_node(self.probe)
        self.nodes = {}
        for ns in namespaces:
            node = cls(context=ctx, namespace=ns, parameter_overrides=[
                Parameter(k, value=v) for k, v in params(ns).items()])
            node.reasons = []
            node.reject = _recorder(node)
            executor.add_node(node)
            self.nodes[ns] = node
        self.fuzz, self.clean = self.nodes['fuzz'], self.nodes.get('clean')
        self._pubs, self._subs, self.got = {}, [], {}

    def publisher(self, ns, msg_type, topic, qos=DATA_QOS):
        """Return the probe's publisher on ``topic`` of twin ``ns``."""
        key = (ns, topic)
        if key not in self._pubs:
            self._pubs[key] = self.probe.create_publisher(
                msg_type, _name(ns, topic), qos)
        return self._pubs[key]

    def listen(self, msg_type, topic, qos=DATA_QOS):
        """Record ``topic`` of both twins in ``got[topic][ns]``."""
        self.got[topic] = {}
        for ns in self.nodes:
            got = self.got[topic][ns] = []
            self._subs.append(self.probe.create_subscription(
                msg_type, _name(ns, topic), got.append, qos))

    def spin(self, cond, what, timeout=WAIT):
        """Spin until ``cond()``; fail with ``what`` (or ``what()``)."""
        if not spin_until(self.executor, cond, timeout):
            pytest.fail(what() if callable(what) else what)

    def matched(self):
        """Wait until every probe endpoint has matched its twin."""
        self.spin(lambda: all(p.get_subscription_count() > 0
                              for p in self._pubs.values())
                  and all(s.get_publisher_count() > 0 for s in self._subs),
                  'the probe never matched the twins', 30.0)


def _name(ns, topic):
    return topic if topic.startswith('/') else '/%s/%s' % (ns, topic)


def _recorder(node):
    """Wrap ``node.reject`` to keep every (what, reason)."""
    reject = node.reject

    def record(what, reason):
        node.reasons.append((what, str(reason)))
        reject(what, reason)
    return record


class Driver:
    """
    Feeds a twin the clean stream, one sample per :meth:`step`.

    Subclasses set ``INPUTS`` (topic: (type, counter name, QoS, chunk))
    and implement :meth:`message`, :meth:`step` and :meth:`outputs`.
    """

    INPUTS = {}

    def __init__(self, twin):
        self.twin = twin
        self.sent = {}
        self.pubs = {ns: {t: twin.publisher(ns, spec[0], t, spec[2])
                          for t, spec in self.INPUTS.items()}
                     for ns in twin.nodes}

    def send(self, topic, k, replace=None):
        """Publish the clean message of k on ``topic`` (fuzz: ``replace``)."""
        msg = self.message(topic, k)
        for ns in self.pubs:
            out = replace if (ns == 'fuzz' and replace is not None) else msg
            self.pubs[ns][topic].publish(out)
        self.sent[topic] = msg

    def message(self, topic, k):
        """Return the clean message of ``topic`` for sample k."""
        raise NotImplementedError

    def queued(self, topic):
        """Return the inputs taken but judged only at the next sample."""
        return 0

    def step(self, k, replace=None):
        """Run sample k through both twins (fuzz gets ``replace``)."""
        raise NotImplementedError

    def outputs(self, ns):
        """Return what twin ``ns`` produced, to compare bitwise."""
        raise NotImplementedError


def inject(driver, topic, msgs, case):
    """Send bad ``msgs`` to the fuzz twin; wait until each is taken."""
    twin, what = driver.twin, driver.INPUTS[topic][1]
    node, pub = twin.fuzz, driver.pubs['fuzz'][topic]
    start = node.counters[what]
    chunk = 100 if pub.qos_profile.depth >= 200 else 5
    if len(msgs) > chunk and all(m is msgs[0] for m in msgs):
        msgs = [serialize_message(msgs[0])] * len(msgs)   # a burst
    for i in range(0, len(msgs), chunk):
        part = msgs[i:i + chunk]
        for m in part:
            pub.publish(m)
        want = start + i + len(part)
        twin.spin(lambda: node.counters[what] + driver.queued(topic)
                  >= want, lambda: (
                      '%s: %d of %d messages counted under rejected.%s; '
                      'last reasons: %s' % (case, node.counters[what] - start,
                                            len(msgs), what,
                                            node.reasons[-3:])))


def run_matrix(driver, topic, cases):
    """Run the rows of one input; then compare the twins' outputs."""
    twin = driver.twin
    node = twin.fuzz
    what = driver.INPUTS[topic][1]
    k = 0
    for k in range(WARM):
        driver.step(k)
    k = WARM
    for case in cases:
        n_reasons, before = len(node.reasons), dict(node.counters)
        msgs = case.build(driver, topic, k)
        if case.reason is None:
            driver.step(k, replace={topic: msgs[0]})
            assert dict(node.counters) == before, (
                '%s: a valid variant was rejected: %s'
                % (case, node.reasons[n_reasons:]))
        else:
            inject(driver, topic, msgs, case)
            driver.step(k)
            assert node.counters[what] == before.get(what, 0) + len(msgs), (
                '%s: %d of %d messages counted; last reasons: %s'
                % (case, node.counters[what] - before.get(what, 0),
                   len(msgs), node.reasons[-3:]))
            got = node.reasons[n_reasons:]
            assert len(got) == len(msgs) and all(
                w == what and case.reason in r for w, r in got), (
                case, got[:3])
        k += 1
    for k in range(k, k + TAIL):
        driver.step(k)
    fuzz, clean = driver.outputs('fuzz'), driver.outputs('clean')
    assert len(fuzz) == len(clean) and len(clean) > 0
    for i, (a, b) in enumerate(zip(fuzz, clean)):
        assert a == b, 'output %d differs from the clean run' % i
    if twin.clean is not None:
        assert twin.clean.rejected == 0, twin.clean.reasons[:3]
    check_diagnostics(twin, what)


def check_diagnostics(twin, what):
    """Check that /diagnostics carries the node's per-reason count."""
    got = []
    sub = twin.probe.create_subscription(DiagnosticArray, '/diagnostics',
                                         got.append, 10)
    node = twin.fuzz
    twin.spin(lambda: sub.get_publisher_count() >= len(twin.nodes),
              'no /diagnostics')

    def seen():
        node.publish_diagnostics()
        for arr in got:
            for st in arr.status:
                if st.hardware_id == node.get_fully_qualified_name():
                    return {kv.key: kv.value for kv in st.values}
        return None
    twin.spin(lambda: seen() is not None, 'the status never came')
    values = seen()
    assert values['rejected.%s' % what] == str(node.counters[what])
    assert values['rejected'] == str(node.rejected)


def _bits(msgs, unpack):
    """Return comparable (k, values bytes) of messages."""
    out = []
    for m in msgs:
        k, v = unpack(m)
        out.append((k, np.asarray(v, dtype=float).tobytes()))
    return out


# -- drivers, one per node -----------------------------------------------------


class FeedbackDriver(Driver):
    """feedback_node: r with preview, u_ff[k], then y[k] triggers u[k]."""

    PREVIEW = 4
    INPUTS = {'joint_states': (JointState, 'measurement', DATA_QOS),
              'reference': (JointTrajectory, 'reference', DATA_QOS),
              'feedforward_block': (JointTrajectory, 'feedforward',
                                    DATA_QOS)}

    def __init__(self, ctx, executor):
        twin = Twin(ctx, executor, FeedbackNode, lambda ns: dict(
            joints=JOINTS, input_timeout=30.0, max_measurement_age=0.0,
            stamped_output=True))
        super().__init__(twin)
        twin.listen(JointState, 'effort_command_stamped')
        twin.listen(Float64MultiArray, 'effort_command')
        twin.matched()

    def message(self, topic, k):
        if topic == 'reference':           # sample k + preview
            k += self.PREVIEW
            return itf.pack_reference(JOINTS, k, TS_NS, STATES[k:k + 1])
        if topic == 'feedforward_block':
            return itf.pack_effort_block(JOINTS, k, TS_NS, [u_of(k)])
        return itf.pack_joint_values(JOINTS, k, TS_NS, y_of(k))

    def step(self, k, replace=None):
        replace = replace or {}
        if k == 0:
            for p in range(self.PREVIEW):
                for ns in NS:
                    self.pubs[ns]['reference'].publish(itf.pack_reference(
                        JOINTS, p, TS_NS, STATES[p:p + 1]))
        for topic in ('reference', 'feedforward_block', 'joint_states'):
            self.send(topic, k, replace.get(topic))
        got = self.twin.got['effort_command_stamped']
        self.twin.spin(lambda: all(len(got[ns]) > k for ns in NS),
                       'no u[%d] from both twins' % k)

    def outputs(self, ns):
        got = self.twin.got
        return _bits(got['effort_command_stamped'][ns], lambda m: itf.
                     unpack_joint_values(m, JOINTS, TS_NS, 'effort')) + [
            np.asarray(m.data).tobytes() for m in got['effort_command'][ns]]


class FeedforwardDriver(Driver):
    """feedforward_node: one reference sample per step; u_ff out."""

    INPUTS = {'actuation_reference': (JointTrajectory, 'reference',
                                      DATA_QOS)}

    def __init__(self, ctx, executor):
        twin = Twin(ctx, executor, FeedforwardNode, lambda ns: dict(
            joints=JOINTS, timed_output=False))
        super().__init__(twin)
        twin.listen(JointTrajectory, 'feedforward_block')
        twin.matched()

    def message(self, topic, k):
        return itf.pack_reference(JOINTS, k, TS_NS, STATES[k:k + 1])

    def step(self, k, replace=None):
        self.send('actuation_reference', k,
                  (replace or {}).get('actuation_reference'))
        nodes = self.twin.nodes
        self.twin.spin(lambda: all(n.ff.stream.received >= k + 1
                                   for n in nodes.values()),
                       'reference %d not taken by both twins' % k)

    def outputs(self, ns):
        got = self.twin.got['feedforward_block']
        self.twin.spin(lambda: sum(len(m.points) for m in got[ns])
                       >= self.twin.nodes[ns].computed,
                       'u_ff still on its way')
        return _bits(got[ns], lambda m: itf.unpack_effort_block(
            m, JOINTS, TS_NS))


class PlantDriver(Driver):
    """plant_simulator_node, lockstep: y[k] out, u[k] in, fine grid out."""

    INPUTS = {'effort_command': (Float64MultiArray, 'command', DATA_QOS)}

    def __init__(self, ctx, executor):
        twin = Twin(ctx, executor, PlantSimulatorNode, lambda ns: dict(
            joints=JOINTS, mode='lockstep', autostart=False,
            input_timeout=30.0,
            command_transient_local=True, initial_position=[0.0, 0.3],
            **PER_PERIOD))
        super().__init__(twin)
        twin.listen(JointState, 'joint_states')
        twin.listen(JointTrajectory, 'output_fine')
        twin.matched()
        for node in twin.nodes.values():
            node.engine.begin()

    def message(self, topic, k):
        return itf.pack_command(u_of(k))

    def step(self, k, replace=None):
        nodes = self.twin.nodes.values()
        assert all(n.engine.k == k and n.engine.waiting for n in nodes), (
            'a plant moved on without its command')
        self.send('effort_command', k, (replace or {}).get('effort_command'))
        fine = self.twin.got['output_fine']
        self.twin.spin(lambda: all(len(fine[ns]) > k for ns in NS)
                       and all(n.engine.k == k + 1 for n in nodes),
                       'period %d not simulated by both twins' % k)

    def outputs(self, ns):
        got, node = self.twin.got, self.twin.nodes[ns]
        self.twin.spin(lambda: len(got['joint_states'][ns]) > node.engine.k,
                       'y still on its way')
        return _bits(got['joint_states'][ns], lambda m: itf.
                     unpack_joint_values(m, JOINTS, TS_NS)) + _bits(
            got['output_fine'][ns], lambda m: itf.unpack_fine(
                m, JOINTS, TS_NS, H_NS))


class TrajectoryDriver(Driver):
    """trajectory_node, sync:=measurement: y[k] in, r and r_fine out."""

    INPUTS = {'joint_states': (JointState, 'measurement', DATA_QOS),
              'goal': (JointTrajectory, 'goal', GOAL_QOS)}
    PARAMS = dict(joints=JOINTS, moves=[0.02, -0.02], scale=[1.0, -2.0],
                  v=0.5, a=20.0, j=2000.0, d=4e5, dwell=0.02,
                  start_delay=0.01, sync='measurement', preview=6,
                  **PER_PERIOD)

    def __init__(self, ctx, executor):
        twin = Twin(ctx, executor, TrajectoryNode, lambda ns: self.PARAMS)
        super().__init__(twin)
        twin.listen(JointTrajectory, 'reference')
        twin.listen(JointTrajectory, 'reference_fine')
        twin.matched()
        self._goals = {}
        self.used_id = None

    def goal(self, k, goal_id=None, points=1):
        """Return a goal: targets that change with k, ``points`` points."""
        msg = JointTrajectory()
        msg.header.frame_id = str(goal_id or uuid.uuid4())
        msg.joint_names = list(JOINTS)
        for p in range(points):
            pt = JointTrajectoryPoint()
            pt.positions = [0.01 * ((k + p) % 3), -0.005 * ((k + p) % 2)]
            msg.points.append(pt)
        return msg

    def queued(self, topic):
        # A goal is planned (and may be rejected) after the next tick.
        return len(self.twin.fuzz._pending) if topic == 'goal' else 0

    def message(self, topic, k):
        if topic == 'joint_states':
            return itf.pack_joint_values(JOINTS, k, TS_NS, y_of(k))
        if k not in self._goals:
            self._goals[k] = self.goal(k)
        return self._goals[k]

    def step(self, k, replace=None):
        replace = replace or {}
        nodes = self.twin.nodes
        if 'goal' in replace or k == 1:       # k = 1: a goal for both
            self.send('goal', k, replace.get('goal'))
            self.used_id = self.sent['goal'].header.frame_id
            self.twin.spin(lambda: all(len(n._pending) == 1
                                       for n in nodes.values()),
                           'the goal of %d not queued by both twins' % k)
        self.send('joint_states', k, replace.get('joint_states'))
        self.twin.spin(lambda: all(n.last_tick == k and not n._pending
                                   for n in nodes.values()),
                       'sample %d not served by both twins' % k)
        fine = self.twin.got['reference_fine']
        self.twin.spin(lambda: all(len(fine[ns]) > k for ns in NS),
                       'reference_fine %d missing' % k)

    def outputs(self, ns):
        got, node = self.twin.got, self.twin.nodes[ns]
        # The goals both twins ran (rejected ones are the fuzz twin's own).
        ran = [(bytes(r.goal_id), r.state) for r in node.goals.records
               if r.state != 'rejected']
        return [node._accepted, ran[-1]] + _bits(
            got['reference'][ns], lambda m: itf.unpack_reference(
                m, JOINTS, TS_NS)) + _bits(
            got['reference_fine'][ns], lambda m: itf.unpack_fine(
                m, JOINTS, TS_NS, H_NS, 3))


class LoggerDriver(Driver):
    """logger_node: the fine grids and stamped values of every period."""

    INPUTS = {'reference_fine': (JointTrajectory, 'reference_fine',
                                 DATA_QOS),
              'output_fine': (JointTrajectory, 'output_fine', DATA_QOS),
              'joint_states': (JointState, 'joint_states', DATA_QOS),
              'feedforward_block': (JointTrajectory, 'feedforward_block',
                                    DATA_QOS),
              'effort_command_block': (JointTrajectory,
                                       'effort_command_block', DATA_QOS)}

    def __init__(self, ctx, executor, folder):
        twin = Twin(ctx, executor, LoggerNode, lambda ns: dict(
            joints=JOINTS, output_dir=str(folder / ns), run_name='run',
            plot=False, **PER_PERIOD))
        super().__init__(twin)
        twin.listen(JointTrajectory, 'tracking_error')
        twin.listen(JointState, 'tracking_error_rms')
        twin.matched()

    def message(self, topic, k):
        t = (k * TS_NS + np.arange(N) * H_NS) * 1e-9
        if topic == 'reference_fine':
            r = np.stack([np.sin(t + j) for j in range(2)], -1)
            msg = itf.pack_fine(JOINTS, k, TS_NS, H_NS, r)
            for i, pt in enumerate(msg.points):
                pt.velocities = np.cos(t[i] + np.arange(2)).tolist()
                pt.accelerations = (-r[i]).tolist()
            return msg
        if topic == 'output_fine':
            y = np.stack([np.sin(t + j) - 1e-3 * np.cos(40 * t + j)
                          for j in range(2)], -1)
            return itf.pack_fine(JOINTS, k, TS_NS, H_NS, y)
        if topic == 'joint_states':
            return itf.pack_joint_values(JOINTS, k, TS_NS, y_of(k))
        sign = 1.0 if topic == 'feedforward_block' else -1.0
        return itf.pack_effort_block(JOINTS, k, TS_NS, [sign * u_of(k)])

    def step(self, k, replace=None):
        replace = replace or {}
        for topic in self.INPUTS:
            self.send(topic, k, replace.get(topic))
        want = 5 * (k + 1)
        nodes = self.twin.nodes.values()
        self.twin.spin(lambda: all(n.received >= want for n in nodes),
                       'period %d not recorded by both twins' % k)

    def outputs(self, ns):
        got, node = self.twin.got, self.twin.nodes[ns]
        self.twin.spin(lambda: len(got['tracking_error_rms'][ns])
                       >= node.complete, 'live error still on its way')
        summary = node.run_summary()
        assert summary.pop('rejected') == dict(node.counters)
        summary = json.dumps(summary, sort_keys=True)
        node.shutdown()                         # writes the bag
        bag = sorted(_decoded(t.split('/', 2)[-1], m) for t, m, _ in
                     read_messages(node.base))
        return _bits(got['tracking_error'][ns], lambda m: itf.unpack_fine(
            m, JOINTS, TS_NS, H_NS)) + [
            (m.header.stamp.sec, m.header.stamp.nanosec,
             np.asarray(m.position).tobytes(), np.asarray(m.effort).tobytes())
            for m in got['tracking_error_rms'][ns]] + [summary] + bag


def _decoded(topic, msg):
    """Return a recorded message as (topic, k, values in joint order)."""
    if topic in ('reference_fine', 'output_fine', 'error_fine'):
        k, v = itf.unpack_fine(msg, JOINTS, TS_NS, H_NS,
                               3 if topic == 'reference_fine' else 1)
    elif topic in ('feedforward_block', 'effort_command_block'):
        k, v = itf.unpack_effort_block(msg, JOINTS, TS_NS)
    else:
        k, v = itf.unpack_joint_values(msg, JOINTS, TS_NS, 'position' if
                                       topic == 'joint_states' else 'effort')
    return topic, k, np.asarray(v).tobytes()


class HardwareDriver(Driver):
    """
    plant_simulator_node with topic-based hardware, in real time.

    No twin: real time depends on arrival instants.  The numbers of a
    real-time run are a function of the accepted input events (instant,
    efforts) alone, so the check is that a bad command adds none and a
    valid variant adds exactly the event the clean command would.
    """

    TOPIC = '/robot_joint_commands'       # the plugin's default topics
    INPUTS = {TOPIC: (JointState, 'command', HARDWARE_COMMAND_QOS)}

    def __init__(self, ctx, executor):
        twin = Twin(ctx, executor, PlantSimulatorNode, lambda ns: dict(
            joints=JOINTS, mode='realtime', command_interface='topic_based'),
            ('fuzz',))
        super().__init__(twin)
        twin.matched()
        self._msgs = {}

    def message(self, topic, k):
        if k not in self._msgs:            # stamped now, as the plugin does
            msg = itf.pack_joint_values(JOINTS, 0, TS_NS, u_of(k), 'effort')
            msg.header.stamp = self.twin.probe.get_clock().now().to_msg()
            self._msgs[k] = msg
        return self._msgs[k]

    def step(self, k, replace=None):
        events = self.twin.fuzz.engine.input_events
        n = len(events)
        # Stamped when sent (a case may have taken longer than the window).
        now = self.twin.probe.get_clock().now().to_msg()
        replace = (replace or {}).get(self.TOPIC)
        for msg in (self.message(self.TOPIC, k), replace):
            if msg is not None:
                msg.header.stamp = now
        self.send(self.TOPIC, k, replace)
        self.twin.spin(lambda: len(events) > n, 'command %d not taken' % k)

    def outputs(self, ns):
        if ns == 'clean':               # what a clean run would have taken
            return [u_of(k).tobytes() for k in sorted(self._msgs)]
        return [u.tobytes() for _, u in self.twin.fuzz.engine.input_events]


# -- the input tests -------------------------------------------------------------


def test_the_matrix_covers_every_input():
    """Every input of endpoints() has a table; every class a row or a why."""
    configs = {
        'feedback': (FeedbackNode, {}),
        'feedforward': (FeedforwardNode, {}),
        'plant': (PlantSimulatorNode, {}),
        'plant_hw': (PlantSimulatorNode, dict(command_interface='topic_based',
                                              mode='realtime')),
        'trajectory': (TrajectoryNode, dict(sync='measurement')),
        'logger': (LoggerNode, {}),
    }
    inputs = set()
    for name, (cls, extra) in configs.items():
        params = cls.PARAMETERS.defaults()
        params.update(extra)
        for topic in cls.endpoints(params)[1]:
            inputs.add(('plant' if name == 'plant_hw' else name, topic))
    assert inputs == set(TABLES), inputs ^ set(TABLES)
    for (node, topic), cases in TABLES.items():
        rows = {c.name for c in cases}
        if {'empty_points', 'empty_names'} & rows:
            rows.add('empty')
        for kind in CLASSES:
            assert kind in rows or (node, topic, kind) in NOT_APPLICABLE, (
                node, topic, kind)


@pytest.mark.parametrize('topic', list(FeedbackDriver.INPUTS))
def test_feedback_node(ros, executor, topic):
    ctx, _ = ros
    run_matrix(FeedbackDriver(ctx, executor), topic,
               TABLES[('feedback', topic)])


def test_feedforward_node(ros, executor):
    ctx, _ = ros
    run_matrix(FeedforwardDriver(ctx, executor), 'actuation_reference',
               TABLES[('feedforward', 'actuation_reference')])


def test_plant_node(ros, executor):
    ctx, _ = ros
    run_matrix(PlantDriver(ctx, executor), 'effort_command',
               TABLES[('plant', 'effort_command')])


def test_trajectory_node(ros, executor):
    ctx, _ = ros
    run_matrix(TrajectoryDriver(ctx, executor), 'joint_states',
               TABLES[('trajectory', 'joint_states')])


def test_trajectory_node_goals(ros, executor):
    ctx, _ = ros
    run_matrix(TrajectoryDriver(ctx, executor), 'goal',
               TABLES[('trajectory', 'goal')])


def test_plant_node_topic_based_hardware(ros, executor):
    ctx, _ = ros
    run_matrix(HardwareDriver(ctx, executor), HardwareDriver.TOPIC,
               TABLES[('plant', HardwareDriver.TOPIC)])


@pytest.mark.parametrize('topic', list(LoggerDriver.INPUTS))
def test_logger_node(ros, executor, topic, tmp_path):
    ctx, _ = ros
    run_matrix(LoggerDriver(ctx, executor, tmp_path), topic,
               TABLES[('logger', topic)])


# -- parameters -----------------------------------------------------------------

HUGE = 10 ** 6       # elements of a huge list

#: Refused on every node: read-only, undeclared, wrong type.
EVERY_NODE = [
    ('ts', 1e300, 'read-only'),
    ('ts', -0.005, 'read-only'),
    ('stamp_window', 10 ** 9, 'read-only'),
    ('joints', ['x'] * HUGE, 'read-only'),
    ('no_such_parameter', 1.0, 'undeclared'),
    ('use_sim_time', 'yes', 'Wrong parameter type'),
]

#: Per node: (name, value, reason) rows, all refused.
PARAMETER_CASES = {
    FeedbackNode: [
        ('input_timeout', -1.0, 'read-only'),
        ('max_effort', 1e300, 'read-only'),
        ('controller.bandwidth', NAN, 'read-only'),
    ],
    PlantSimulatorNode: [
        ('input_timeout', -1.0, 'read-only'),
        ('model.m', 1e300, 'read-only'),
        ('mass_scale', [1.0] * HUGE, 'read-only'),
    ],
    FeedforwardNode: [
        ('theta', ['x'] * 6, 'Wrong parameter type'),
        ('theta', 1.0, 'Wrong parameter type'),
        ('theta', [NAN] * 6, 'non-finite'),
        ('theta', [INF] * 6, 'non-finite'),
        ('theta', [1e300] * 6, 'must lie in'),
        ('theta', [0.01], '2 x 3 = 6 entries'),
        ('theta', [0.01] * HUGE, '2 x 3 = 6 entries'),
        ('orders', [1], 'read-only'),
        ('position_limit', -1.0, 'read-only'),
    ],
    TrajectoryNode: [
        ('v', 'fast', 'Wrong parameter type'),
        ('v', NAN, 'out of range'),
        ('v', -1.0, 'out of range'),
        ('v', 1e300, 'out of range'),
        ('a', 1e300, 'out of range'),
        ('d', 1e-300, 'no plan'),
        ('dwell', -1.0, 'out of range'),
        ('start_delay', 1e300, 'out of range'),
        ('repeat', 10 ** 6, 'out of range'),
        ('repeat', 0, 'out of range'),
        ('quantize', 'yes', 'Wrong parameter type'),
        ('moves', [NAN], 'must lie in'),
        ('moves', [1e300], 'must lie in'),
        ('moves', [0.01] * HUGE, 'at most'),
        ('moves', ['x'], 'Wrong parameter type'),
        ('scale', [1.0], 'one entry per joint'),
        ('start', [NAN, 0.0], 'must lie in'),
        ('goal_frame', 0, 'out of range'),
        ('goal_frame', 10 ** 9, 'out of range'),
        ('position_min', [NAN, 0.0], 'must lie in'),
        ('position_max', [1.0], 'one entry per joint'),
        ('position_max', [1.0] * HUGE, 'one entry per joint'),
        ('preview', 0, 'read-only'),
        ('sync', 'timer', 'read-only'),
    ],
    LoggerNode: [
        ('run_name', '../../escaped_run', 'plain name'),
        ('run_name', '', 'plain name'),
        ('run_name', 5, 'Wrong parameter type'),
        ('plot', 'yes', 'Wrong parameter type'),
        ('samples', -1, 'read-only'),
        ('position_limit', NAN, 'read-only'),
    ],
}


def _same(a, b):
    """Return whether two parameter values are equal (NaN equals NaN)."""
    return np.array_equal(np.asarray(a, dtype=object),
                          np.asarray(b, dtype=object)) if isinstance(
        a, list) or isinstance(b, list) else (a == b or a != a and b != b)


@pytest.mark.parametrize('cls', list(PARAMETER_CASES),
                         ids=lambda c: c.NAME)
def test_parameters(ros, executor, cls, tmp_path):
    """Refused with a reason through SetParameters; unchanged; still up."""
    ctx, _ = ros
    params = dict(joints=JOINTS)
    cases = EVERY_NODE + PARAMETER_CASES[cls]
    if cls is TrajectoryNode:
        params = TrajectoryDriver.PARAMS
    if cls is LoggerNode:
        params = dict(params, output_dir=str(tmp_path))
        blocker = tmp_path / 'a_file'
        blocker.write_text('not a folder')
        cases = cases + [('output_dir', str(blocker / 'x'), 'not usable')]
    node = cls(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    probe = Probe(ctx, name='param_probe')
    for n in (node, probe):
        executor.add_node(n)
    name = node.get_fully_qualified_name()
    client = probe.create_client(SetParameters, name + '/set_parameters')
    matched = probe.create_client(Trigger, name + '/matched')
    assert spin_until(executor, client.service_is_ready, 30.0)
    for pname, value, reason in cases:
        declared = node.has_parameter(pname)
        before = node.get_parameter(pname).value if declared else None
        req = SetParameters.Request(parameters=[
            Parameter(pname, value=value).to_parameter_msg()])
        fut = client.call_async(req)
        assert spin_until(executor, fut.done, 30.0), (pname, 'no reply')
        res = fut.result().results[0]
        assert not res.successful, (pname, str(value)[:40])
        assert reason in res.reason, (pname, res.reason)
        if declared:
            assert _same(node.get_parameter(pname).value, before), pname
        else:
            assert not node.has_parameter(pname)
    # The node still serves: its own service answers.
    fut = matched.call_async(Trigger.Request())
    assert spin_until(executor, fut.done, 10.0) and fut.result().success
