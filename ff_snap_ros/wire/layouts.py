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
Message layouts of ff_snap_ros: packing, unpacking and validation.

Every topic uses a common_interfaces type; the layouts are documented in
``docs/interfaces.md`` and implemented only here, so nodes and users' code
share them.

Time and sample index.  All nodes share one ROS clock (sim time from the
plant simulator's ``/clock`` in lockstep, wall time otherwise).  Control
sample ``k`` is the instant ``k * Ts`` of that clock, with ``Ts`` a whole
number of nanoseconds; fine-grid point ``i`` of period ``k`` is
``k * Ts + i * h``.  An index is recovered from a stamp exactly, in integer
nanoseconds.

Layouts
-------
reference (trajectory_msgs/JointTrajectory)
    ``header.stamp`` = time of the first point's sample; ``joint_names``;
    ``points[p].time_from_start = p * Ts``; per point ``positions = r``,
    ``velocities = r'``, ``accelerations = r''`` (per joint) and
    ``effort = [r'''_1 .. r'''_J, r''''_1 .. r''''_J]`` (2J values: jerk
    then snap; a length that no trajectory controller accepts as efforts).
fine grid: ``reference_fine`` (exact r(t), r', r''), ``output_fine`` (true
    y(t)) and the logger's ``tracking_error`` (e(t)), in one of two layouts
    (``fine_layout``); a message carries P >= 1 whole consecutive periods
    (``fine_batch``), point ``i`` of it at ``k0 Ts + i h``.
fine grid, compact (std_msgs/Float64MultiArray; the default)
    ``layout.dim`` = [``sample`` (size P), ``point`` (N), ``joint:<name>,..``
    (J), ``field:position[,velocity,acceleration]`` (d)], outermost first,
    each ``stride`` the product of the sizes from it inwards;
    ``layout.data_offset = 3`` and ``data[0:3]`` = [k0, Ts in ns, epoch as
    a number (the 12 hexadecimal digits of the writer's epoch id; 0 for
    none)]; then the P N J d values, row-major.  One buffer per message.
fine grid, trajectory (trajectory_msgs/JointTrajectory; self-describing)
    ``header.stamp = k0 Ts``, ``header.frame_id`` = epoch;
    ``points[i].time_from_start = i h`` (i < P N), ``positions`` = the
    value of each joint, and for ``reference_fine`` ``velocities`` = r',
    ``accelerations`` = r''.
measurement (sensor_msgs/JointState)
    ``header.stamp = k Ts``; ``name``; ``position = y[k]``.
stamped effort (sensor_msgs/JointState)
    ``header.stamp = k Ts``; ``name``; ``effort`` = the command for sample k
    (``feedforward_stamped``, ``effort_command_stamped``).
effort block (trajectory_msgs/JointTrajectory)
    consecutive commands of one stream in one message (``feedforward_block``,
    ``effort_command_block``): ``header.stamp = k0 Ts``,
    ``header.frame_id`` = epoch (and timing); ``joint_names``; per point
    ``time_from_start = p Ts`` and ``effort`` = the J values of sample
    ``k0 + p``; ``positions``, ``velocities``, ``accelerations`` empty.
effort command (std_msgs/Float64MultiArray)
    one value per joint in the configured joint order, empty layout: what
    ros2_control's ``effort_controllers/JointGroupEffortController`` (a
    forward command controller) accepts on ``~/commands``.
joint command (sensor_msgs/JointState)
    what ros2_control's ``joint_state_topic_hardware_interface`` publishes
    for joints whose one command interface is effort: ``name`` = the
    joints of the ``<ros2_control>`` tag in its order, ``effort[i]`` for
    ``name[i]``, ``position`` and ``velocity`` empty, ``header.stamp`` =
    the sender's ``now()`` (not on the sample grid).
hardware state (sensor_msgs/JointState)
    what that interface reads back: ``header.stamp = k Ts``, ``name``, and
    each field it is given (of position, velocity, effort) with one finite
    value per name; the fields not given are empty.
controller trajectory (trajectory_msgs/JointTrajectory)
    what a ros2_control ``joint_trajectory_controller`` takes on
    ``~/joint_trajectory``: ``header.stamp`` the start; ``joint_names``;
    per point ``time_from_start`` (strictly increasing), J ``positions``,
    ``velocities``, ``accelerations`` and J ``effort`` (the feedforward's
    point spacing: :func:`ff_snap_ros.core.jtc.zoh_points`).
"""

import array
import functools
import hashlib
import math
import re
import uuid

from action_msgs.msg import GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ff_snap_ros.wire import cdr
from ff_snap_ros.wire.cdr import JointTrajectoryView, MultiArrayView
from ff_snap_ros.core.errors import InterfaceError

__all__ = [
    'COMPACT_HEADER', 'FINE_FIELDS', 'FINE_TYPE_NAMES', 'FINE_TYPES',
    'FinePacker', 'InterfaceError', 'duration_ns', 'epoch_id', 'epoch_of',
    'fresh_epoch', 'frame_timing', 'is_loop_epoch', 'loop_frame',
    'TIMING_KEYS', 'writer_says',
    'fine_layout',
    'fine_periods', 'index_of', 'name_permutation', 'set_epoch',
    'pack_command', 'pack_controller_trajectory', 'pack_effort_block',
    'unpack_effort_block', 'wire_effort_block', 'consecutive',
    'pack_fine', 'pack_hardware_state', 'pack_joint_values', 'pack_reference', 'period_ns',
    'stamp_ns', 'to_time', 'unpack_command', 'unpack_controller_trajectory',
    'unpack_fine',
    'unpack_joint_command', 'unpack_joint_values', 'unpack_reference',
    'command_reader', 'wire_clock', 'wire_command', 'wire_fine',
    'wire_joint_values',
    'wire_reference',
]

STATE_WIDTH = 5  # r, r', r'', r''', r''''

#: A JointTrajectory, as a message or read from its bytes (cdr).
_TRAJECTORIES = (JointTrajectory, JointTrajectoryView)

#: The JointState fields a hardware state may fill, in message order.
STATE_FIELDS = ('position', 'velocity', 'effort')


def period_ns(seconds, name='ts'):
    """Return a period in whole nanoseconds, or raise ``ValueError``."""
    try:
        seconds = float(seconds)
    except (TypeError, ValueError):
        raise ValueError('%s must be a number, got %r' % (name, seconds)) \
            from None
    if not math.isfinite(seconds) or seconds <= 0:
        raise ValueError('%s must be finite and > 0, got %r'
                         % (name, seconds))
    ns = round(seconds * 1e9)
    if ns < 1 or abs(ns - seconds * 1e9) > 1e-3:
        raise ValueError('%s must be a whole number of nanoseconds, got %r'
                         % (name, seconds))
    return int(ns)


def stamp_ns(stamp):
    """builtin_interfaces/Time to integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def duration_ns(d):
    """builtin_interfaces/Duration to integer nanoseconds."""
    return int(d.sec) * 1_000_000_000 + int(d.nanosec)


def to_time(ns):
    """Integer nanoseconds to builtin_interfaces/Time."""
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _to_duration(ns):
    ns = int(ns)
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def epoch_of(msg):
    """
    Return a loop message's epoch id ('' if none).

    ``header.frame_id`` (as :func:`epoch_id`); a compact fine-grid message
    carries it in its header values (:data:`COMPACT_HEADER`).
    """
    if isinstance(msg, (Float64MultiArray, MultiArrayView)):
        data = msg.data
        if len(data) < COMPACT_HEADER:
            return ''
        return _epoch_text(data[2]) or ''  # unpack_fine refuses a bad one
    return epoch_id(msg.header.frame_id)


def set_epoch(msg, epoch):
    """Tag a packed loop message with its epoch id; return it."""
    if isinstance(msg, Float64MultiArray):
        msg.data[2] = _epoch_number(epoch)
    else:
        msg.header.frame_id = epoch
    return msg


def index_of(ns, step_ns):
    """Exact index of an instant on a grid of ``step_ns``, or raise."""
    k, rest = divmod(int(ns), int(step_ns))
    if rest:
        raise InterfaceError('stamp %d ns is not on the %d ns grid'
                             % (ns, step_ns))
    return k


def name_permutation(msg_names, expected):
    """Permutation from message order to ``expected`` order, or raise."""
    names = list(msg_names)
    if names == list(expected):
        return None
    unknown = [n for n in names if n not in expected]
    missing = [n for n in expected if n not in names]
    if unknown or missing or len(set(names)) != len(names):
        raise InterfaceError('joint names %s do not match the configured %s'
                             ' (unknown: %s, missing: %s)'
                             % (names, list(expected), unknown, missing))
    return np.array([names.index(n) for n in expected])


def _finite(values, what):
    arr = np.asarray(values, dtype=float)
    if not np.isfinite(arr).all():      # the method: no dispatch wrapper
        raise InterfaceError('%s contains non-finite values' % what)
    return arr


# -- reference ---------------------------------------------------------------

def pack_reference(names, first_index, ts_ns, states):
    """
    Pack reference samples with preview into a JointTrajectory.

    Parameters
    ----------
    names : sequence of str
        Joint names, J.
    first_index : int
        Sample index k0 of the first point.
    ts_ns : int
        Control period [ns].
    states : ndarray, shape (P, J, 5)
        ``[r, r', r'', r''', r'''']`` of each point and joint.

    """
    states = np.asarray(states, dtype=float)
    msg = JointTrajectory()
    msg.header.stamp = to_time(first_index * ts_ns)
    msg.joint_names = list(names)
    pts = []
    for p in range(states.shape[0]):
        s = states[p]
        pt = JointTrajectoryPoint()
        pt.positions = s[:, 0].tolist()
        pt.velocities = s[:, 1].tolist()
        pt.accelerations = s[:, 2].tolist()
        pt.effort = s[:, 3].tolist() + s[:, 4].tolist()
        pt.time_from_start = _to_duration(p * ts_ns)
        pts.append(pt)
    msg.points = pts
    return msg


def wire_reference(names, first_index, ts_ns, states, epoch=''):
    """
    Return the CDR bytes of :func:`pack_reference` (+ its epoch).

    The same message, written directly (:mod:`ff_snap_ros.wire.cdr`), with no
    point objects built.
    """
    states = np.asarray(states, dtype=float)
    return cdr.encode_uniform_trajectory(
        first_index * ts_ns, epoch, names, states[:, :, 0], states[:, :, 1],
        states[:, :, 2], np.concatenate([states[:, :, 3], states[:, :, 4]],
                                        axis=1),
        np.arange(len(states)) * ts_ns)


def unpack_reference(msg, names, ts_ns):
    """
    Validate a reference message and return its samples.

    Returns
    -------
    first_index : int
    states : ndarray, shape (P, J, 5), in the order of ``names``

    Raises
    ------
    InterfaceError
        Unknown or missing joints, wrong lengths, off-grid times, non-finite
        values.

    """
    perm = name_permutation(msg.joint_names, names)
    j = len(names)
    k0 = index_of(stamp_ns(msg.header.stamp), ts_ns)
    arrays = getattr(msg, 'arrays', None)       # read at once (cdr)
    if arrays is None or arrays[0].shape[1] != j or not np.array_equal(
            arrays[4], np.arange(len(arrays[4])) * ts_ns):
        arrays = _reference_points(msg.points, j, ts_ns)
    pos, vel, acc, eff = arrays[:4]
    out = np.empty((len(pos), j, STATE_WIDTH))
    out[:, :, 0] = pos
    out[:, :, 1] = vel
    out[:, :, 2] = acc
    out[:, :, 3] = eff[:, :j]
    out[:, :, 4] = eff[:, j:]
    _finite(out, 'reference')
    if perm is not None:
        out = out[:, perm, :]
    return k0, out


def _reference_points(points, j, ts_ns):
    """Check a reference's points one by one; their fields as arrays."""
    if not points:
        raise InterfaceError('reference message has no points')
    for p, pt in enumerate(points):
        if duration_ns(pt.time_from_start) != p * ts_ns:
            raise InterfaceError('point %d: time_from_start must be %d ns'
                                 % (p, p * ts_ns))
        if (len(pt.positions), len(pt.velocities), len(pt.accelerations),
                len(pt.effort)) != (j, j, j, 2 * j):
            raise InterfaceError(
                'point %d: expected %d positions, velocities, accelerations '
                'and %d effort (jerk, snap) values' % (p, j, 2 * j))
    return tuple(np.array([getattr(pt, f) for pt in points], dtype=float)
                 for f in ('positions', 'velocities', 'accelerations',
                           'effort'))


# -- runtime goals -------------------------------------------------------------

#: GoalStatus values of each goal state (action_msgs/GoalStatus).  A
#: rejected goal never runs; it is listed as ABORTED, and its event says
#: 'rejected' with the reason.  A preempted goal is CANCELED.
GOAL_STATUS = {
    'accepted': GoalStatus.STATUS_ACCEPTED,
    'executing': GoalStatus.STATUS_EXECUTING,
    'succeeded': GoalStatus.STATUS_SUCCEEDED,
    'preempted': GoalStatus.STATUS_CANCELED,
    'aborted': GoalStatus.STATUS_ABORTED,
    'rejected': GoalStatus.STATUS_ABORTED,
}


def goal_id_of(msg):
    """
    Return the goal id: ``header.frame_id`` if a UUID, else a new one.

    Returns ``(16 bytes, given)``; a client that wants to follow its goal
    in ``goal_status`` puts its own UUID (text form) in ``frame_id``.
    """
    try:
        return uuid.UUID(msg.header.frame_id).bytes, True
    except (ValueError, AttributeError, TypeError):
        return uuid.uuid4().bytes, False


def unpack_goal(msg, names, max_points):
    """
    Validate a goal (JointTrajectory) and return its targets.

    ``joint_names`` in any order, a subset of ``names`` (the others hold);
    each point's ``positions`` are the targets, ``time_from_start`` the
    earliest arrival.  Velocities, accelerations and efforts are ignored.

    Returns
    -------
    targets : ndarray, shape (P, J)
        In ``names`` order; NaN where the joint is not named.
    earliest : ndarray, shape (P,)
        [s].
    ignored : bool
        Whether a point carried velocities, accelerations or efforts.

    """
    given = list(msg.joint_names)
    if not given:
        raise InterfaceError('goal names no joints')
    if len(set(given)) != len(given):
        raise InterfaceError('goal names a joint twice: %s' % given)
    unknown = [n for n in given if n not in names]
    if unknown:
        raise InterfaceError('goal names unknown joints %s (configured: %s)'
                             % (unknown, list(names)))
    count = len(msg.points)
    if count == 0:
        raise InterfaceError('goal has no points')
    if count > max_points:
        raise InterfaceError('goal has %d points; at most %d'
                             % (count, max_points))
    cols = [list(names).index(n) for n in given]
    targets = np.full((count, len(names)), np.nan)
    earliest = np.empty(count)
    ignored = False
    for p, pt in enumerate(msg.points):
        if len(pt.positions) != len(given):
            raise InterfaceError('goal point %d has %d positions for %d '
                                 'joints' % (p, len(pt.positions),
                                             len(given)))
        targets[p, cols] = _finite(pt.positions, 'goal point %d' % p)
        ns = duration_ns(pt.time_from_start)
        if ns < 0:
            raise InterfaceError('goal point %d: negative time_from_start'
                                 % p)
        earliest[p] = ns * 1e-9
        ignored |= bool(len(pt.velocities) or len(pt.accelerations)
                        or len(pt.effort))
    return targets, earliest, ignored


def pack_goal_status(records, stamp_of):
    """Pack goal records (``core.goals.GoalRecord``) as a GoalStatusArray."""
    msg = GoalStatusArray()
    out = []
    for rec in records:
        st = GoalStatus()
        st.goal_info.goal_id.uuid = list(rec.goal_id)
        st.goal_info.stamp = to_time(stamp_of(rec))
        st.status = GOAL_STATUS[rec.state]
        out.append(st)
    msg.status_list = out
    return msg


def pack_goal_event(rec, node, values):
    """
    Pack one goal's change as a DiagnosticStatus: id, state and timing.

    ``name`` is the goal id (UUID text), ``message`` the state and reason,
    ``values`` the figures (switch sample, planned end time, method, ...).
    """
    st = DiagnosticStatus()
    st.level = (DiagnosticStatus.WARN if rec.state in ('rejected', 'aborted')
                else DiagnosticStatus.OK)
    st.name = str(uuid.UUID(bytes=bytes(rec.goal_id)))
    st.message = rec.state + (': ' + rec.reason if rec.reason else '')
    st.hardware_id = node
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return st


# -- fine grid -----------------------------------------------------------------

#: Fine-grid layouts: the message type of each (``fine_layout``).
FINE_TYPES = {'compact': Float64MultiArray, 'trajectory': JointTrajectory}
#: Their rosbag2 type names.
FINE_TYPE_NAMES = {'compact': 'std_msgs/msg/Float64MultiArray',
                   'trajectory': 'trajectory_msgs/msg/JointTrajectory'}
#: Field names of the compact layout's innermost dimension, in order.
FINE_FIELDS = ('position', 'velocity', 'acceleration')
#: The compact layout's header: k0, Ts [ns], epoch (``layout.data_offset``).
COMPACT_HEADER = 3
_EXACT = 2 ** 53                 # integers a float64 holds exactly
_EPOCH_DIGITS = 12               # hexadecimal digits of an epoch id
_EPOCH_ID = re.compile('[0-9a-f]{%d}' % _EPOCH_DIGITS)


def fine_layout(name):
    """Return a fine-grid layout name, or raise ``ValueError``."""
    if name not in FINE_TYPES:
        raise ValueError('fine_layout must be one of %s, got %r'
                         % (sorted(FINE_TYPES), name))
    return name


def fresh_epoch():
    """Return a new epoch id: 12 random lower-case hexadecimal digits."""
    return uuid.uuid4().hex[:_EPOCH_DIGITS]


def is_loop_epoch(text):
    """Return whether a ``frame_id`` is a loop node's epoch id (not a robot's)."""
    return bool(text) and bool(_frame_parts(text)[0])


#: What a loop node says of its timing after the epoch in ``frame_id``
#: (:func:`loop_frame`), in this order: ``ts`` [ns], the plant's ``mode``
#: and its ``actuation_delay`` [ns].
TIMING_KEYS = ('ts', 'mode', 'actuation_delay')
_TIMING_ITEM = re.compile(r';([a-z_]+)=([0-9a-z_]+)')
_LOOP_FRAME = re.compile(r'(?:[0-9a-f]{%d})?(?:;[a-z_]+=[0-9a-z_]+)*'
                         % _EPOCH_DIGITS)


def loop_frame(epoch, timing):
    """
    Return the ``header.frame_id`` of a loop message: epoch, then timing.

    ``<epoch>;ts=<ns>[;mode=<mode>;actuation_delay=<ns>]``: the writer's
    epoch id (:func:`fresh_epoch`) and what it says of its timing
    (``timing``, keys of :data:`TIMING_KEYS`), so that a reader can tell
    a writer that runs in another mode or at another ts
    (docs/interfaces.md, "Loop timing").
    """
    return epoch + ''.join(';%s=%s' % (k, timing[k]) for k in TIMING_KEYS
                           if k in timing)


@functools.lru_cache(maxsize=256)
def _frame_parts(text):
    """Return ``(epoch, timing)`` of a loop frame_id, ``(None, None)`` else."""
    if _LOOP_FRAME.fullmatch(text) is None:
        return None, None
    head = text.split(';', 1)[0]
    timing = {}
    for key, value in _TIMING_ITEM.findall(text[len(head):]):
        timing[key] = int(value) if value.isdigit() else value
    return head, (timing or None)


def frame_timing(text):
    """
    Return what a loop frame_id says of its writer's timing, or None.

    ``{'ts': ns, ...}`` (:func:`loop_frame`); None for a bare epoch id or
    a foreign ``frame_id``, which say nothing of it.
    """
    return _frame_parts(text)[1]


@functools.lru_cache(maxsize=256)
def epoch_id(text):
    """
    Return the epoch id that a message's epoch text stands for.

    The nodes' ids (12 lower-case hexadecimal digits) and '' stand for
    themselves, also followed by the writer's timing (:func:`loop_frame`).
    Any other ``frame_id`` (a foreign writer's, e.g.
    ``base_link`` on a robot's ``joint_states``) stands for the first 12
    hexadecimal digits of its SHA-1, so that both fine-grid layouts carry
    it and every comparison of epochs agrees (:func:`epoch_of`).
    """
    head = _frame_parts(text)[0]
    if head is not None:
        return head
    return hashlib.sha1(text.encode('utf-8', 'surrogatepass')).hexdigest()[
        :_EPOCH_DIGITS]


def writer_says(msg):
    """
    Return what a loop message says of its writer: ``(timing, joints)``.

    ``timing`` as :func:`frame_timing` gives it (for a compact fine-grid
    message, ``{'ts': ns}`` from its header), None when the message says
    nothing of it (a foreign or bare-epoch writer); ``joints`` the names
    in the writer's order, or None.  Never raises: a malformed message
    says nothing, and its reader's checks refuse it.
    """
    if isinstance(msg, (Float64MultiArray, MultiArrayView)):
        try:
            ts = msg.data[1]
            label = msg.layout.dim[2].label
        except (IndexError, AttributeError):
            return None, None
        timing = {'ts': int(ts)} if ts == ts and 0 < ts < _EXACT and \
            ts == int(ts) else None
        names = label[len('joint:'):].split(',') \
            if label.startswith('joint:') else None
        return timing, names
    names = msg.joint_names if isinstance(msg, _TRAJECTORIES) else msg.name
    return frame_timing(msg.header.frame_id), list(names)


def _epoch_number(epoch):
    epoch = epoch_id(epoch) if epoch else ''
    return float(int(epoch, 16)) if epoch else 0.0


def _epoch_text(number):
    """Return the epoch id of a compact header's number; None if invalid."""
    if not (math.isfinite(number) and number == int(number) and
            0 <= number < 16 ** _EPOCH_DIGITS):
        return None
    number = int(number)
    return '%012x' % number if number else ''


def _compact_dims(periods, n, j, d):
    """Sizes and strides of the compact layout's four dimensions."""
    return (periods, n, j, d), (periods * n * j * d, n * j * d, j * d, d)


def _compact_labels(names, fields):
    return ('sample', 'point', 'joint:' + ','.join(names),
            'field:' + ','.join(FINE_FIELDS[:fields]))


def pack_fine(names, index, ts_ns, h_ns, values, layout='trajectory',
              epoch=''):
    """
    Fine-grid values of one or more whole periods as one message.

    Parameters
    ----------
    names : sequence of str
        Joint names, J.
    index : int
        Control sample k0 of the first period.
    ts_ns, h_ns : int
        Control period and fine step [ns].
    values : ndarray, shape (P N, J) or (P N, J, d), d <= 3
        Positions (and velocities, accelerations) of each joint at each
        fine point of P consecutive periods.
    layout : {'trajectory', 'compact'}
        The message type (module docstring, ``fine grid``).
    epoch : str
        The epoch id (``header.frame_id``; in the compact header).

    """
    values, n = _fine_values(names, ts_ns, h_ns, values)
    n_pts, j, d = values.shape
    if fine_layout(layout) == 'compact':
        periods = n_pts // n
        msg = Float64MultiArray()
        sizes, strides = _compact_dims(periods, n, j, d)
        msg.layout.dim = [MultiArrayDimension(label=lab, size=s, stride=st)
                          for lab, s, st in zip(_compact_labels(names, d),
                                                sizes, strides)]
        msg.layout.data_offset = COMPACT_HEADER
        flat = np.empty(COMPACT_HEADER + values.size)
        flat[0] = int(index)
        flat[1] = int(ts_ns)
        flat[2] = _epoch_number(epoch)
        flat[COMPACT_HEADER:] = values.reshape(-1)
        msg.data = array.array('d', flat.tobytes())
        return msg
    msg = JointTrajectory()
    msg.header.stamp = to_time(int(index) * ts_ns)
    msg.header.frame_id = epoch
    msg.joint_names = list(names)
    pts = []
    fields = ('positions', 'velocities', 'accelerations')[:d]
    for i, row in enumerate(values):
        pt = JointTrajectoryPoint()
        for c, name in enumerate(fields):
            setattr(pt, name, row[:, c].tolist())
        pt.time_from_start = _to_duration(i * h_ns)
        pts.append(pt)
    msg.points = pts
    return msg


def _fine_values(names, ts_ns, h_ns, values):
    """Return fine values as (P N, J, d) floats and N, or raise."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 2:
        values = values[:, :, None]
    n_pts, j, d = values.shape
    n = ts_ns // h_ns
    if n_pts % n or not n_pts or j != len(names) or not 1 <= d <= 3:
        raise ValueError('fine values must have shape (P %d, %d[, <=3]), got'
                         ' %s' % (n, len(names), values.shape))
    return values, n


def wire_fine(names, index, ts_ns, h_ns, values, layout='trajectory',
              epoch=''):
    """
    Return the CDR bytes of :func:`pack_fine`, written directly.

    The same message (:mod:`ff_snap_ros.wire.cdr`), with no Python message
    built: what a node publishes and records of its fine grids.
    """
    values, n = _fine_values(names, ts_ns, h_ns, values)
    n_pts, j, d = values.shape
    if fine_layout(layout) == 'compact':
        sizes, strides = _compact_dims(n_pts // n, n, j, d)
        flat = np.empty(COMPACT_HEADER + values.size)
        flat[0] = int(index)
        flat[1] = int(ts_ns)
        flat[2] = _epoch_number(epoch)
        flat[COMPACT_HEADER:] = values.reshape(-1)
        return cdr.encode_multiarray(
            tuple(zip(_compact_labels(names, d), sizes, strides)),
            COMPACT_HEADER, flat)
    empty = ()
    cols = [values[:, :, c] for c in range(d)] + [None] * (3 - d)
    return cdr.encode_joint_trajectory(
        int(index) * ts_ns, epoch, names,
        [tuple(empty if c is None else c[i] for c in cols)
         + (empty, i * h_ns) for i in range(n_pts)])


class FinePacker:
    """
    The fine-grid stream of one publisher: whole periods, ``batch`` a message.

    :meth:`add` takes one period at a time and returns the messages that
    are complete (a list, usually empty or one): ``batch`` consecutive
    periods of one epoch per message.  A period that does not follow the
    last one, or of another epoch, first closes the pending message.
    :meth:`flush` returns the pending periods as a last, shorter message
    (at the end of a run).  ``wire``: the messages as their CDR bytes
    (:func:`wire_fine`), to publish or record as they are.  ``firsts``
    holds the first period of each message the last call returned.
    """

    def __init__(self, names, ts_ns, h_ns, layout='trajectory', batch=1,
                 wire=False):
        self.names = list(names)
        self.wire = bool(wire)
        self.ts_ns, self.h_ns = int(ts_ns), int(h_ns)
        self.layout = fine_layout(layout)
        if int(batch) < 1:
            raise ValueError('fine_batch must be >= 1, got %r' % (batch,))
        self.batch = int(batch)
        self._rows = []
        self._first = None
        self._epoch = ''
        self.firsts = []

    def pack(self, index, values, epoch=''):
        """Return one message of whole periods from ``index`` (no batching)."""
        return pack_fine(self.names, index, self.ts_ns, self.h_ns, values,
                         self.layout, epoch)

    def add(self, index, values, epoch=''):
        """
        Take period ``index``: values (N, J) or (N, J, d); return messages.

        The values are copied.
        """
        out = []
        self.firsts = []
        if self._rows and (index != self._first + len(self._rows) or
                           epoch != self._epoch):
            out = self._pack()
        if not self._rows:
            self._first, self._epoch = int(index), epoch
        self._rows.append(np.array(values, dtype=float))
        if len(self._rows) >= self.batch:
            out += self._pack()
        return out

    def flush(self):
        """Return the pending periods as one message (a list of 0 or 1)."""
        self.firsts = []
        return self._pack()

    def _pack(self):
        if not self._rows:
            return []
        values = np.concatenate(self._rows) if len(self._rows) > 1 \
            else self._rows[0]
        pack = wire_fine if self.wire else pack_fine
        msg = pack(self.names, self._first, self.ts_ns, self.h_ns, values,
                   self.layout, self._epoch)
        self._rows = []
        self.firsts.append(self._first)
        return [msg]


def fine_periods(msg, substeps):
    """
    Return how many periods a fine-grid message says it carries.

    Read from the message's sizes alone, before any value is converted:
    the bounded-cost check of a consumer (:func:`unpack_fine`'s
    ``max_periods``).  Raises ``InterfaceError`` for a message of neither
    layout's shape.
    """
    if isinstance(msg, _TRAJECTORIES):
        n_pts = len(msg.points)
    else:
        dims = msg.layout.dim
        if len(dims) != 4:
            raise InterfaceError('compact fine-grid message must have 4 '
                                 'dimensions (sample, point, joint, field),'
                                 ' got %d' % len(dims))
        return int(dims[0].size)
    if n_pts % substeps:
        raise InterfaceError('fine message must have a multiple of %d '
                             'points, got %d' % (substeps, n_pts))
    return n_pts // substeps


def unpack_fine(msg, names, ts_ns, h_ns, derivatives=1, max_periods=None):
    """
    Validate a fine-grid message of either layout.

    Parameters
    ----------
    msg : JointTrajectory or Float64MultiArray
        The message (``trajectory`` or ``compact`` layout).
    names : sequence of str
        Configured joint names, J.
    ts_ns, h_ns : int
        Control period and fine step [ns].
    derivatives : {1, 2, 3}
        How many of positions, velocities, accelerations each point must
        carry (``reference_fine`` carries r, r', r'').
    max_periods : int, optional
        The most periods a message may carry: checked before any value is
        converted.

    Returns
    -------
    k : int
        Sample index of the first period.
    values : ndarray, shape (P N, J) for ``derivatives=1``, else (P N, J, d)
        In time order and in the order of ``names``; P = 1 for one period.

    """
    n = ts_ns // h_ns
    periods = fine_periods(msg, n)
    if periods < 1:
        raise InterfaceError('a fine message must carry at least one period,'
                             ' got none')
    if max_periods is not None and periods > max_periods:
        raise InterfaceError('a fine message may carry at most %d periods '
                             '(stamp_window), got %d' % (max_periods,
                                                         periods))
    if isinstance(msg, _TRAJECTORIES):
        return _unpack_fine_trajectory(msg, names, ts_ns, h_ns, derivatives)
    return _unpack_fine_compact(msg, names, ts_ns, n, periods, derivatives)


def _unpack_fine_compact(msg, names, ts_ns, n, periods, derivatives):
    dims = msg.layout.dim
    j = len(names)
    d = int(dims[3].size)
    sizes = tuple(int(x.size) for x in dims)
    strides = tuple(int(x.stride) for x in dims)
    if (sizes, strides) != _compact_dims(periods, n, j, d) \
            or not derivatives <= d <= 3:
        raise InterfaceError('compact fine-grid message: sizes %s and strides'
                             ' %s do not describe (P, %d points, %d joints, '
                             '%d to 3 fields)' % (sizes, strides, n, j,
                                                  derivatives))
    labels = tuple(x.label for x in dims)
    expected = _compact_labels(names, d)
    perm = None
    if labels != expected:
        if labels[:2] != expected[:2] or labels[3] != expected[3] or \
                not labels[2].startswith('joint:'):
            raise InterfaceError('compact fine-grid labels must be %s, got %s'
                                 % (list(expected), list(labels)))
        perm = name_permutation(labels[2][len('joint:'):].split(','), names)
    if msg.layout.data_offset != COMPACT_HEADER or \
            len(msg.data) != COMPACT_HEADER + periods * n * j * d:
        raise InterfaceError('compact fine-grid message must have data_offset'
                             ' %d and %d values, got %d and %d'
                             % (COMPACT_HEADER, COMPACT_HEADER
                                + periods * n * j * d,
                                msg.layout.data_offset, len(msg.data)))
    data = np.frombuffer(msg.data, dtype=float) \
        if isinstance(msg.data, array.array) else np.asarray(msg.data, float)
    k0, step, epoch = data[:COMPACT_HEADER]
    if step != ts_ns:
        raise InterfaceError('compact fine-grid message is for Ts = %r ns, '
                             'not %d' % (step, ts_ns))
    if not (math.isfinite(k0) and k0 == int(k0) and abs(k0) < _EXACT and
            _epoch_text(epoch) is not None):
        raise InterfaceError('compact fine-grid header must hold a whole '
                             'sample index and epoch, got %r, %r'
                             % (k0, epoch))
    vals = data[COMPACT_HEADER:].reshape(periods * n, j, d)[:, :, :derivatives]
    _finite(vals, 'fine-grid values')
    if perm is not None:
        vals = vals[:, perm]
    return int(k0), (vals[:, :, 0] if derivatives == 1 else vals.copy())


def _unpack_fine_trajectory(msg, names, ts_ns, h_ns, derivatives):
    perm = name_permutation(msg.joint_names, names)
    k = index_of(stamp_ns(msg.header.stamp), ts_ns)
    n_pts = len(msg.points)
    j = len(names)
    fields = ('positions', 'velocities', 'accelerations')[:derivatives]
    vals = np.empty((n_pts, j, derivatives))
    for i, pt in enumerate(msg.points):
        if duration_ns(pt.time_from_start) != i * h_ns:
            raise InterfaceError('point %d: time_from_start must be %d ns'
                                 % (i, i * h_ns))
        for d, name in enumerate(fields):
            got = getattr(pt, name)
            if len(got) != j:
                raise InterfaceError('point %d: expected %d %s, got %d'
                                     % (i, j, name, len(got)))
            vals[i, :, d] = got
    _finite(vals, 'fine-grid values')
    if perm is not None:
        vals = vals[:, perm]
    return k, (vals[:, :, 0] if derivatives == 1 else vals)


# -- stamped per-joint values (measurement, stamped efforts) -------------------

def pack_joint_values(names, index, ts_ns, values, field='position'):
    """Pack a JointState at sample k with ``field`` (position or effort)."""
    msg = JointState()
    msg.header.stamp = to_time(index * ts_ns)
    msg.name = list(names)
    setattr(msg, field, np.asarray(values, dtype=float).tolist())
    return msg


def wire_joint_values(names, index, ts_ns, values, field='position',
                      epoch=''):
    """
    Return the CDR bytes of :func:`pack_joint_values` (+ its epoch).

    The same message, written directly (:mod:`ff_snap_ros.wire.cdr`): what the
    loop publishes per sample, with no Python message built.
    """
    return cdr.encode_joint_values(index * ts_ns, epoch, names, field,
                                   values)


def unpack_joint_values(msg, names, ts_ns, field='position'):
    """Validate a JointState: ``(k, values (J,))`` in ``names`` order."""
    perm = name_permutation(msg.name, names)
    k = index_of(stamp_ns(msg.header.stamp), ts_ns)
    vals = getattr(msg, field)
    if len(vals) != len(names):
        raise InterfaceError('expected %d %s values, got %d'
                             % (len(names), field, len(vals)))
    vals = _finite(np.array(vals, dtype=float), field)   # its own copy
    if perm is not None:
        vals = vals[perm]
    return k, vals


# -- effort blocks (u_ff, u of consecutive samples) ----------------------------

def pack_effort_block(names, first_index, ts_ns, values, epoch=''):
    """Pack the efforts of samples k0 .. k0 + P - 1, (P, J), as one message."""
    values = _block_values(names, values)
    msg = JointTrajectory()
    msg.header.stamp = to_time(int(first_index) * ts_ns)
    msg.header.frame_id = epoch
    msg.joint_names = list(names)
    msg.points = [JointTrajectoryPoint(
        effort=row.tolist(), time_from_start=_to_duration(p * ts_ns))
        for p, row in enumerate(values)]
    return msg


def wire_effort_block(names, first_index, ts_ns, values, epoch=''):
    """Return the CDR bytes of :func:`pack_effort_block`, written directly."""
    values = _block_values(names, values)
    return cdr.encode_joint_trajectory(
        int(first_index) * ts_ns, epoch, names,
        [((), (), (), row, p * ts_ns) for p, row in enumerate(values)])


def _block_values(names, values):
    values = np.asarray(values, dtype=float)
    if values.ndim != 2 or not len(values) or \
            values.shape[1] != len(names):
        raise ValueError('an effort block is (P >= 1, %d) values, got %s'
                         % (len(names), values.shape))
    return values


def consecutive(samples):
    """Yield ``(k0, values)`` per run of consecutive ``(k, value)`` pairs."""
    run = []
    for k, v in samples:
        if run and k != run[0][0] + len(run):
            yield run[0][0], [u for _, u in run]
            run = []
        run.append((k, v))
    if run:
        yield run[0][0], [u for _, u in run]


def unpack_effort_block(msg, names, ts_ns, max_points=None):
    """
    Validate an effort block: ``(k0, values (P, J))`` in ``names`` order.

    ``max_points``: the most samples a block may carry, checked before any
    value is read.  Raises InterfaceError for points off the sample grid,
    of another length, with positions, velocities or accelerations, or
    with non-finite values.
    """
    perm = name_permutation(msg.joint_names, names)
    k0 = index_of(stamp_ns(msg.header.stamp), ts_ns)
    points = msg.points
    if not points:
        raise InterfaceError('an effort block must carry at least one '
                             'sample, got none')
    if max_points is not None and len(points) > max_points:
        raise InterfaceError('an effort block may carry at most %d samples '
                             '(stamp_window), got %d'
                             % (max_points, len(points)))
    j = len(names)
    for p, pt in enumerate(points):
        if duration_ns(pt.time_from_start) != p * ts_ns:
            raise InterfaceError('point %d: time_from_start must be %d ns'
                                 % (p, p * ts_ns))
        if len(pt.effort) != j or len(pt.positions) or \
                len(pt.velocities) or len(pt.accelerations):
            raise InterfaceError('point %d: expected %d effort values and '
                                 'no positions, velocities or accelerations'
                                 % (p, j))
    vals = _finite(np.array([pt.effort for pt in points], dtype=float),
                   'effort')
    if perm is not None:
        vals = vals[:, perm]
    return k0, vals


# -- effort command ------------------------------------------------------------

def pack_command(values):
    """Float64MultiArray of one effort per joint (forward-command layout)."""
    msg = Float64MultiArray()
    msg.data = np.asarray(values, dtype=float).tolist()
    return msg


def wire_command(values):
    """Return the CDR bytes of :func:`pack_command` (written directly)."""
    return cdr.encode_flat_multiarray(values)


def command_reader(joints):
    """
    Return ``read(data)``: an effort command's values from its bytes, fast.

    ``read`` gives what :func:`unpack_command` gives (a fresh array of
    ``joints`` finite values) for the bytes of a command of this layout,
    and None for any other bytes: decode and validate those in full.
    """
    flat = cdr.flat_multiarray_reader(joints)

    def read(data):
        got = flat(data)
        return None if got is None else np.array(got, dtype=float)
    return read


def wire_clock(ns):
    """Return the CDR bytes of the ``rosgraph_msgs/Clock`` at ``ns``."""
    return cdr.encode_clock(ns)


def unpack_command(msg, joints):
    """Validate an effort command: ``values (J,)``."""
    if len(msg.data) != joints:
        raise InterfaceError('effort command must have %d values (one per '
                             'joint), got %d' % (joints, len(msg.data)))
    return _finite(np.array(msg.data, dtype=float), 'effort command')


# -- topic-based hardware (ros2_control joint_state_topic_hardware_interface) --

def pack_hardware_state(names, index, ts_ns, values):
    """
    Pack the state a topic-based hardware interface reads, at sample k.

    Parameters
    ----------
    names : sequence of str
        Joint names, J.
    index : int
        Sample k (``header.stamp = k Ts``).
    ts_ns : int
        Control period [ns].
    values : mapping
        ``{field: (J,) values}`` for fields of :data:`STATE_FIELDS`; the
        interface reads every non-empty field by index, so each has J
        values and the fields not given stay empty.

    """
    msg = JointState()
    msg.header.stamp = to_time(index * ts_ns)
    msg.name = list(names)
    for field, vals in values.items():
        if field not in STATE_FIELDS:
            raise InterfaceError('state field must be one of %s, got %r'
                                 % (list(STATE_FIELDS), field))
        vals = np.asarray(vals, dtype=float).reshape(-1)
        if vals.size != len(msg.name):
            raise InterfaceError('%s must have %d values, got %d'
                                 % (field, len(msg.name), vals.size))
        setattr(msg, field, _finite(vals, field).tolist())
    return msg


def unpack_joint_command(msg, names):
    """
    Validate a topic-based hardware command: ``(stamp_ns, efforts)``.

    ``efforts`` (J,) is in ``names`` order, or None when every effort is
    NaN: command interfaces that no controller has written yet
    (ros2_control starts them at NaN, and the interface publishes them).

    Raises
    ------
    InterfaceError
        Unknown, missing or repeated names; position or velocity commands;
        not one effort per name; some efforts non-finite.

    """
    perm = name_permutation(msg.name, names)
    if len(msg.position) or len(msg.velocity):
        raise InterfaceError(
            'only effort commands are simulated, got %d position and %d '
            'velocity values (give every joint one command interface, '
            'effort)' % (len(msg.position), len(msg.velocity)))
    if len(msg.effort) != len(msg.name):
        raise InterfaceError('expected %d effort values (one per name), got'
                             ' %d' % (len(msg.name), len(msg.effort)))
    effort = np.asarray(msg.effort, dtype=float)
    stamp = stamp_ns(msg.header.stamp)
    if np.all(np.isnan(effort)):
        return stamp, None
    effort = _finite(effort, 'effort command')
    if perm is not None:
        effort = effort[perm]
    return stamp, effort


# -- controller trajectory (JointTrajectoryController) ---------------------------

def pack_controller_trajectory(names, stamp, times_ns, positions, velocities,
                               accelerations, effort):
    """
    Pack points for a JointTrajectoryController.

    Parameters
    ----------
    names : sequence of str
        Joint names, J.
    stamp : int
        ``header.stamp`` [ns].
    times_ns : sequence of int, shape (P,)
        ``time_from_start`` of each point [ns].
    positions, velocities, accelerations, effort : ndarray, shape (P, J)
        The fields of each point, per joint.

    """
    msg = JointTrajectory()
    msg.header.stamp = to_time(stamp)
    msg.joint_names = list(names)
    fields = [np.asarray(a, dtype=float) for a in
              (positions, velocities, accelerations, effort)]
    pts = []
    for p, t in enumerate(times_ns):
        pt = JointTrajectoryPoint()
        pt.positions = fields[0][p].tolist()
        pt.velocities = fields[1][p].tolist()
        pt.accelerations = fields[2][p].tolist()
        pt.effort = fields[3][p].tolist()
        pt.time_from_start = _to_duration(t)
        pts.append(pt)
    msg.points = pts
    return msg


def unpack_controller_trajectory(msg, names):
    """
    Validate a controller trajectory.

    Returns
    -------
    stamp : int
        ``header.stamp`` [ns].
    times_ns : ndarray of int, shape (P,)
    positions, velocities, accelerations, effort : ndarray, shape (P, J)
        In the order of ``names``.

    Raises
    ------
    InterfaceError
        Unknown or missing joints, no points, times not strictly
        increasing, a field without one value per joint, non-finite values.

    """
    perm = name_permutation(msg.joint_names, names)
    j = len(names)
    if not msg.points:
        raise InterfaceError('controller trajectory has no points')
    times = np.array([duration_ns(pt.time_from_start) for pt in msg.points],
                     dtype=np.int64)
    if np.any(np.diff(times) <= 0):
        raise InterfaceError('time_from_start must be strictly increasing')
    out = np.empty((4, len(msg.points), j))
    for p, pt in enumerate(msg.points):
        for f, name in enumerate(('positions', 'velocities',
                                  'accelerations', 'effort')):
            got = getattr(pt, name)
            if len(got) != j:
                raise InterfaceError('point %d: expected %d %s, got %d'
                                     % (p, j, name, len(got)))
            out[f, p] = got
    _finite(out, 'controller trajectory')
    if perm is not None:
        out = out[:, :, perm]
    return (stamp_ns(msg.header.stamp), times, out[0], out[1], out[2],
            out[3])
