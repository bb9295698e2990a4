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
The wire form (CDR) of the loop's per-sample messages, without rclpy.

In the lockstep loop most of the cost of a message is not DDS but turning
it into Python objects and back: rclpy builds a ``JointState`` with its
``Header`` and ``Time`` for every reader (17 us here), and converts every
published one (7 us more, plus building it).  A node that takes the bytes
(a raw subscription) and reads the few fields it needs, and publishes
bytes it wrote itself, pays a fraction of that (``bench/bench_loop.py``
measures it).  This module reads and writes exactly those bytes for the
types of the loop's hot path: ``sensor_msgs/JointState``,
``std_msgs/Float64MultiArray``, ``trajectory_msgs/JointTrajectory`` (the
reference) and ``rosgraph_msgs/Clock``.

The format is the one rmw_fastrtps uses (XCDR1, plain CDR): a 4-byte
encapsulation header (``00 01``: little endian, ``00 00``: big endian),
then the fields in order, each primitive aligned to its size relative to
the end of that header; a string is a uint32 length (with the NUL) and
its bytes; a sequence a uint32 count and its elements (8-byte elements
aligned to 8 only when there is at least one).  Both byte orders are read;
little endian is written.  Trailing bytes after the message are ignored
(rclpy's own serializer leaves some).

Decoding returns a *view* with the attributes :mod:`ff_snap_ros.wire.layouts`
reads from a message (``header.stamp.sec``, ``name``, ``position``,
``layout.dim[i].label``, ``data``, ...), so one set of unpacking and
validation functions serves both.  Anything that is not a well-formed
message of the type raises :class:`InterfaceError`, and every count is
checked against the bytes that are left before anything is allocated.
"""

import re
import struct

import numpy as np

from ff_snap_ros.core.errors import InterfaceError

__all__ = ['ClockView', 'DECODERS', 'JointStateStream', 'JointStateView',
           'JointTrajectoryView', 'MultiArrayView', 'PointView',
           'decode_clock',
           'decode_joint_state', 'decode_joint_trajectory',
           'decode_multiarray', 'encode_clock', 'encode_joint_state',
           'encode_flat_multiarray', 'encode_joint_values',
           'encode_uniform_trajectory',
           'flat_multiarray_reader',
           'decoder_for', 'encode_joint_trajectory', 'encode_multiarray',
           'type_name']

_LE = b'\x00\x01\x00\x00'
_ORDERS = {b'\x00\x01': '<', b'\x00\x00': '>'}


class _Stamp:
    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec, nanosec):
        self.sec = sec
        self.nanosec = nanosec


class _Header:
    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp, frame_id):
        self.stamp = stamp
        self.frame_id = frame_id


class JointStateView:
    """A decoded ``sensor_msgs/JointState``; arrays are float64 ndarrays."""

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort', 'raw')

    def __init__(self, header, name, position, velocity, effort, raw=None):
        self.header = header
        self.name = name
        self.position = position
        self.velocity = velocity
        self.effort = effort
        self.raw = raw          # the bytes it was read from


class _Dim:
    __slots__ = ('label', 'size', 'stride')

    def __init__(self, label, size, stride):
        self.label = label
        self.size = size
        self.stride = stride


class _Layout:
    __slots__ = ('dim', 'data_offset')

    def __init__(self, dim, data_offset):
        self.dim = dim
        self.data_offset = data_offset


class MultiArrayView:
    """A decoded ``std_msgs/Float64MultiArray``; ``data`` is an ndarray."""

    __slots__ = ('layout', 'data', 'raw')

    def __init__(self, layout, data, raw=None):
        self.layout = layout
        self.data = data
        self.raw = raw          # the bytes it was read from


class PointView:
    """A decoded ``trajectory_msgs/JointTrajectoryPoint``."""

    __slots__ = ('positions', 'velocities', 'accelerations', 'effort',
                 'time_from_start')

    def __init__(self, positions, velocities, accelerations, effort,
                 time_from_start):
        self.positions = positions
        self.velocities = velocities
        self.accelerations = accelerations
        self.effort = effort
        self.time_from_start = time_from_start


class JointTrajectoryView:
    """
    A decoded ``trajectory_msgs/JointTrajectory``.

    ``arrays``, when the points are uniform (every point has J positions,
    velocities and accelerations and 2J efforts, J >= 1: the loop's
    reference), holds them as arrays read in one go: ``(positions (P, J),
    velocities, accelerations, effort (P, 2J), time_from_start_ns (P,))``;
    ``points`` is then built from them only if asked for.  None otherwise.
    """

    __slots__ = ('header', 'joint_names', '_points', 'raw', 'arrays',
                 '_stamps')

    def __init__(self, header, joint_names, points, raw=None, arrays=None,
                 stamps=None):
        self.header = header
        self.joint_names = joint_names
        self._points = points
        self.raw = raw          # the bytes it was read from
        self.arrays = arrays
        self._stamps = stamps   # with arrays: (sec, nanosec) as written

    @property
    def points(self):
        """Return the PointViews, built from ``arrays`` when first asked."""
        if self._points is None:
            pos, vel, acc, eff, _ = self.arrays
            sec, nsec = self._stamps
            self._points = [
                PointView(pos[p], vel[p], acc[p], eff[p],
                          _Stamp(int(sec[p]), int(nsec[p])))
                for p in range(len(pos))]
        return self._points


class ClockView:
    """A decoded ``rosgraph_msgs/Clock``."""

    __slots__ = ('clock',)

    def __init__(self, clock):
        self.clock = clock


_U32 = {'<': struct.Struct('<I').unpack_from,
        '>': struct.Struct('>I').unpack_from}
_I32 = {'<': struct.Struct('<i').unpack_from,
        '>': struct.Struct('>i').unpack_from}
_STAMP_LE = struct.Struct('<iI').unpack_from
_EMPTY = np.empty(0)
_EMPTY.flags.writeable = False


class _Reader:
    """Sequential CDR reads from a buffer, every one bounds-checked."""

    __slots__ = ('buf', 'pos', 'end', 'order', 'what', '_u32', '_i32')

    def __init__(self, data, what):
        self.what = what
        if len(data) < 4:
            raise InterfaceError('%s: %d bytes, not a CDR message'
                                 % (what, len(data)))
        self.order = _ORDERS.get(bytes(data[:2]))
        if self.order is None:
            raise InterfaceError('%s: encapsulation %s is not plain CDR'
                                 % (what, bytes(data[:2]).hex()))
        self._u32 = _U32[self.order]
        self._i32 = _I32[self.order]
        self.buf = memoryview(data)[4:]
        self.pos = 0
        self.end = len(self.buf)

    def _need(self, n):
        if self.pos + n > self.end:
            raise InterfaceError('%s: truncated (needs %d bytes at %d of %d)'
                                 % (self.what, n, self.pos, self.end))

    def u32(self):
        pos = self.pos + (-self.pos & 3)
        if pos + 4 > self.end:
            self.pos = pos
            self._need(4)
        self.pos = pos + 4
        return self._u32(self.buf, pos)[0]

    def i32(self):
        pos = self.pos + (-self.pos & 3)
        if pos + 4 > self.end:
            self.pos = pos
            self._need(4)
        self.pos = pos + 4
        return self._i32(self.buf, pos)[0]

    def string(self):
        n = self.u32()
        pos = self.pos
        if pos + n > self.end:
            self._need(n)
        self.pos = pos + n
        if not n:
            return ''
        raw = self.buf[pos:pos + n]
        if raw[n - 1]:
            raise InterfaceError('%s: string without its terminating NUL'
                                 % self.what)
        try:
            return str(raw[:n - 1], 'utf-8')
        except UnicodeDecodeError:
            raise InterfaceError('%s: string is not UTF-8' % self.what) \
                from None

    def count(self, least):
        """Read a sequence length, bounded by the bytes left (``least`` each)."""
        n = self.u32()
        if n * least > self.end - self.pos:
            raise InterfaceError('%s: a sequence of %d elements cannot fit '
                                 'in the %d bytes left'
                                 % (self.what, n, self.end - self.pos))
        return n

    def strings(self):
        return [self.string() for _ in range(self.count(4))]

    def doubles(self):
        n = self.count(8)
        if not n:
            return _EMPTY
        pos = self.pos + (-self.pos & 7)
        if pos + 8 * n > self.end:
            self.pos = pos
            self._need(8 * n)
        self.pos = pos + 8 * n
        if self.order == '<':
            return np.frombuffer(self.buf, dtype=float, count=n, offset=pos)
        return np.frombuffer(self.buf, dtype='>f8', count=n,
                             offset=pos).astype(float)

    def stamp(self):
        return _Stamp(self.i32(), self.u32())


#: The frame_id and names of recent JointState streams: the bytes from
#: the end of the stamp to the first sequence of doubles, and what they say.
#: A stream's messages differ only in the stamp and the values, so these
#: bytes are compared, not parsed again (at most _PREFIXES kept).
_JS_PREFIX = {}
_PREFIXES = 64


def decode_joint_state(data):
    """Read a ``sensor_msgs/JointState`` from its CDR bytes; a view."""
    r = _Reader(data, 'JointState')
    stamp = r.stamp()
    # The prefix of a known stream?  The length of frame_id (at 8) and the
    # first bytes select a candidate; equal bytes mean equal fields.
    cand = _JS_PREFIX.get((r.order, bytes(r.buf[8:24])))
    if cand is not None and bytes(r.buf[8:8 + len(cand[0])]) == cand[0]:
        prefix, frame_id, names = cand
        r.pos = 8 + len(prefix)
    else:
        start = r.pos
        frame_id = r.string()
        names = r.strings()
        if len(_JS_PREFIX) >= _PREFIXES:
            _JS_PREFIX.clear()
        _JS_PREFIX[(r.order, bytes(r.buf[8:24]))] = (
            bytes(r.buf[start:r.pos]), frame_id, tuple(names))
        names = tuple(names)
    header = _Header(stamp, frame_id)
    return JointStateView(header, list(names), r.doubles(), r.doubles(),
                          r.doubles(), data)


class JointStateStream:
    """
    The messages of one JointState stream whose layout is known: fast reads.

    A stream's messages differ only in the stamp and the values of one
    field: once :meth:`learn` has seen a message that decoded and
    validated cleanly, :meth:`read` takes the next ones by comparing
    every other byte with it (frame_id, names, the counts, the padding)
    and reading the stamp and the values where they were; no view is
    built.  Anything else (another layout, another frame_id, values that
    are not finite) returns None: the caller then takes the full path,
    which decides and says why.
    """

    __slots__ = ('_len', '_mid', '_tail', '_off', '_end', '_values',
                 'frame_id')

    def __init__(self):
        self._len = None
        self.frame_id = None

    def learn(self, data, field, count):
        """
        Take ``data`` (a valid message) as the stream's layout.

        ``field``: the one field with ``count`` values; the other two
        must be empty.  Returns whether the layout was taken.
        """
        data = bytes(data)
        try:
            view = decode_joint_state(data)
        except InterfaceError:
            return False
        fields = ('position', 'velocity', 'effort')
        if data[:4] != _LE or any(
                len(getattr(view, f)) != (count if f == field else 0)
                for f in fields):
            return False
        # The values' offset: the field's count is the last uint32 before
        # them (8-aligned after the header); the others are empty.
        r = _Reader(data, 'JointState')
        r.stamp()
        r.string()
        r.strings()
        for f in fields:
            if f == field:
                r.count(8)
                off = 4 + r.pos + (-r.pos & 7)
                break
            r.count(8)
        end = off + 8 * count
        self._len = len(data)
        self._mid = data[12:off]
        self._tail = data[end:]
        self._off, self._end = off, end
        self._values = struct.Struct('<%dd' % count).unpack_from
        self.frame_id = view.header.frame_id
        return True

    def read(self, data):
        """
        Return ``(stamp_ns, values)`` of a message of the learnt layout.

        ``values`` is a tuple of finite floats; None if ``data`` is not of
        that layout or holds a value that is not finite.
        """
        if len(data) != self._len or data[12:self._off] != self._mid or \
                data[self._end:] != self._tail or data[:4] != _LE:
            return None
        values = self._values(data, self._off)
        if not _all_finite(values):
            return None
        sec, nsec = _STAMP_LE(data, 4)
        return sec * 1_000_000_000 + nsec, values


def _all_finite(values):
    """Whether every float of a (short) tuple is finite (no numpy call)."""
    for v in values:
        if v - v != 0.0:                          # inf or nan
            return False
    return True


def decode_multiarray(data):
    """Read a ``std_msgs/Float64MultiArray`` from its CDR bytes; a view."""
    r = _Reader(data, 'Float64MultiArray')
    dims = [_Dim(r.string(), r.u32(), r.u32()) for _ in range(r.count(12))]
    layout = _Layout(dims, r.u32())
    return MultiArrayView(layout, r.doubles(), data)


def decode_joint_trajectory(data):
    """Read a ``trajectory_msgs/JointTrajectory`` from its bytes; a view."""
    r = _Reader(data, 'JointTrajectory')
    header = _Header(r.stamp(), r.string())
    names = r.strings()
    # A point is at least four counts and a duration: 24 bytes.
    count = r.count(24)
    if r.order == '<':
        got = _uniform_points(r.buf, r.pos, r.end, count)
        if got is not None:
            return JointTrajectoryView(header, names, None, data, got[:5],
                                       got[5:])
    points = [PointView(r.doubles(), r.doubles(), r.doubles(), r.doubles(),
                        r.stamp()) for _ in range(count)]
    return JointTrajectoryView(header, names, points, data)


def _uniform_points(buf, pos, end, count):
    """
    Read ``count`` uniform points starting at ``pos`` at once, or None.

    Returns ``(positions, velocities, accelerations, effort,
    time_from_start_ns, sec, nanosec)``, the last two as written.

    Uniform: every point has J >= 1 positions, velocities and
    accelerations and 2J efforts (little endian).  After the first
    count, every field starts 8-aligned, so the points are records of
    5J + 5 words: [count, pad] J values, three times, [count, pad] 2J
    values, [sec, nanosec].  The first count sits in the first or the
    second half of the first word, as ``pos`` is 8-aligned or not (a
    sequence's padding is skipped, whatever its bytes).  Anything else
    returns None, and the caller reads the points one by one.
    """
    if count < 1 or pos + 4 > end:
        return None
    j = _U32['<'](buf, pos)[0]
    if j < 1:
        return None
    words, fields, time = _point_record(j)
    base = pos - (pos & 7)
    if base + 8 * words * count > end:
        return None
    u = np.frombuffer(buf, dtype='<u4', count=2 * words * count,
                      offset=base).reshape(count, 2 * words)
    counts = u[:, [2 * w for w, _ in fields]]               # a copy
    if pos & 7:                          # the first count: second half
        counts[0, 0] = u[0, 1]
    if (counts != [n for _, n in fields]).any():
        return None
    f = np.frombuffer(buf, dtype='<f8', count=words * count,
                      offset=base).reshape(count, words)
    t = u[:, 2 * time:].astype(np.int64)
    sec = t[:, 0] - ((t[:, 0] >> 31) << 32)            # int32
    return tuple(f[:, w + 1:w + 1 + n] for w, n in fields) + (
        sec * 1_000_000_000 + t[:, 1], sec, t[:, 1])


def _point_record(j):
    """
    Return the words of a uniform point record of J joints.

    ``(words, fields, time)``: its length in 8-byte words; for positions,
    velocities, accelerations and effort, the word of the field's count
    (its values follow) and their number; the word of time_from_start.
    The one layout :func:`_uniform_points` reads and
    :func:`encode_uniform_trajectory` writes.
    """
    fields = ((0, j), (j + 1, j), (2 * j + 2, j), (3 * j + 3, 2 * j))
    return 5 * j + 5, fields, 5 * j + 4


def decode_clock(data):
    """Read a ``rosgraph_msgs/Clock`` from its CDR bytes; a view."""
    return ClockView(_Reader(data, 'Clock').stamp())


class _Writer:
    """Little-endian CDR writes into a growing bytearray."""

    __slots__ = ('out',)

    def __init__(self):
        self.out = bytearray(_LE)

    def _align(self, n):
        pad = -(len(self.out) - 4) % n
        if pad:
            self.out += bytes(pad)

    def u32(self, v):
        self._align(4)
        self.out += struct.pack('<I', v)

    def i32(self, v):
        self._align(4)
        self.out += struct.pack('<i', v)

    def string(self, s):
        raw = s.encode('utf-8') + b'\x00'
        self.u32(len(raw))
        self.out += raw

    def strings(self, items):
        self.u32(len(items))
        for s in items:
            self.string(s)

    def doubles(self, values):
        arr = np.ascontiguousarray(values, dtype='<f8').ravel()
        self.u32(arr.size)
        if arr.size:
            self._align(8)
            self.out += arr.tobytes()

    def stamp(self, ns):
        ns = int(ns)
        self.i32(ns // 1_000_000_000)
        self.u32(ns % 1_000_000_000)

    def done(self):
        self._align(4)       # CDR pads a message to a multiple of 4
        return bytes(self.out)


_JS_HEAD = {}
_STAMP = struct.Struct('<iI').pack
_COUNT = struct.Struct('<I').pack


def encode_joint_state(stamp_ns, frame_id, names, position=(), velocity=(),
                       effort=()):
    """Write a ``sensor_msgs/JointState`` as CDR bytes (little endian)."""
    key = (frame_id, tuple(names))
    head = _JS_HEAD.get(key)
    if head is None:             # frame_id and names, written once a stream
        w = _Writer()
        w.stamp(0)
        w.string(frame_id)
        w.strings(names)
        head = bytes(w.out[12:])
        if len(_JS_HEAD) >= _PREFIXES:
            _JS_HEAD.clear()
        _JS_HEAD[key] = head
    ns = int(stamp_ns)
    out = bytearray(_LE)
    out += _STAMP(ns // 1_000_000_000, ns % 1_000_000_000)
    out += head
    for values in (position, velocity, effort):
        arr = np.ascontiguousarray(values, dtype='<f8').ravel()
        pad = -len(out) & 3
        if pad:
            out += bytes(pad)
        out += _COUNT(arr.size)
        if arr.size:
            pad = -(len(out) - 4) & 7          # aligned after the header
            if pad:
                out += bytes(pad)
            out += arr.tobytes()
    pad = -len(out) & 3
    if pad:
        out += bytes(pad)
    return bytes(out)


#: The per-sample streams' templates: (frame_id, names, field, count) ->
#: (the bytes between the stamp and the values, the bytes after them,
#: the values' packer).
_JV_TEMPLATE = {}


def encode_joint_values(stamp_ns, frame_id, names, field, values):
    """
    :func:`encode_joint_state` of one field of ``values``, the others empty.

    The same bytes, from a template of the stream (its frame_id, names and
    counts, written once by :func:`encode_joint_state`): only the stamp and
    the values are written per message.
    """
    key = (frame_id, tuple(names), field, len(values))
    tpl = _JV_TEMPLATE.get(key)
    if tpl is None:
        if not len(values):              # no values: nothing to align
            return encode_joint_state(stamp_ns, frame_id, names)
        data = encode_joint_state(0, frame_id, names,
                                  **{field: [0.0] * len(values)})
        stream = JointStateStream()
        stream.learn(data, field, len(values))
        tpl = (stream._mid, stream._tail,
               struct.Struct('<%dd' % len(values)).pack)
        if len(_JV_TEMPLATE) >= _PREFIXES:
            _JV_TEMPLATE.clear()
        _JV_TEMPLATE[key] = tpl
    ns = int(stamp_ns)
    return b''.join((_LE, _STAMP(ns // 1_000_000_000, ns % 1_000_000_000),
                     tpl[0], tpl[2](*values), tpl[1]))


def encode_multiarray(dims, data_offset, data):
    """
    Write a ``std_msgs/Float64MultiArray`` as CDR bytes (little endian).

    ``dims`` is a sequence of ``(label, size, stride)``.
    """
    w = _Writer()
    w.u32(len(dims))
    for label, size, stride in dims:
        w.string(label)
        w.u32(size)
        w.u32(stride)
    w.u32(data_offset)
    w.doubles(data)
    return w.done()


_FLAT = {}


def encode_flat_multiarray(values):
    """
    :func:`encode_multiarray` with an empty layout: the same bytes, fast.

    The bytes before the values depend only on their count (written once
    per count by :func:`encode_multiarray`); the values are packed after.
    """
    prefix, values_struct = _flat_template(len(values))
    return prefix + values_struct.pack(*values)


def _flat_template(n):
    """Return the bytes before a flat array's n values, and their Struct."""
    tpl = _FLAT.get(n)
    if tpl is None:
        if len(_FLAT) >= _PREFIXES:
            _FLAT.clear()
        head = encode_multiarray((), 0, [0.0] * n)
        tpl = _FLAT[n] = (head[:len(head) - 8 * n],
                          struct.Struct('<%dd' % n))
    return tpl


def flat_multiarray_reader(count):
    """
    Return ``read(data)``: the values of a flat ``Float64MultiArray``, fast.

    For a stream of ``count`` values with an empty layout (the forward
    command controllers' layout, :func:`.layouts.pack_command`):
    ``read`` returns the values (a tuple of finite floats) of bytes that
    are exactly such a message in little-endian CDR (the padding
    included), else None, and the caller takes the full path
    (:func:`decode_multiarray`), which decides and says why.
    """
    if count < 1:
        raise ValueError('a flat array reader needs count >= 1')
    prefix, values_struct = _flat_template(count)
    off = len(prefix)
    size = off + values_struct.size
    values = values_struct.unpack_from

    def read(data):
        if len(data) != size or data[:off] != prefix:
            return None
        got = values(data, off)
        return got if _all_finite(got) else None
    return read


def encode_joint_trajectory(stamp_ns, frame_id, names, points):
    """
    Write a ``trajectory_msgs/JointTrajectory`` as CDR bytes.

    ``points``: a sequence of ``(positions, velocities, accelerations,
    effort, time_from_start_ns)``.
    """
    w = _Writer()
    w.stamp(stamp_ns)
    w.string(frame_id)
    w.strings(names)
    w.u32(len(points))
    for positions, velocities, accelerations, effort, t_ns in points:
        w.doubles(positions)
        w.doubles(velocities)
        w.doubles(accelerations)
        w.doubles(effort)
        w.stamp(t_ns)
    return w.done()


def encode_uniform_trajectory(stamp_ns, frame_id, names, positions,
                              velocities, accelerations, effort, times_ns):
    """
    :func:`encode_joint_trajectory` of uniform points, written at once.

    ``positions``, ``velocities``, ``accelerations``: (P, J), J >= 1;
    ``effort``: (P, 2J); ``times_ns``: (P,) time_from_start.  The same
    bytes, from one record array (the layout :func:`_uniform_points`
    reads) instead of a write per field.
    """
    pos = np.asarray(positions, dtype=float)
    count, j = pos.shape
    if not count or not j:
        raise ValueError('uniform points need P >= 1 and J >= 1')
    w = _Writer()
    w.stamp(stamp_ns)
    w.string(frame_id)
    w.strings(names)
    w.u32(count)
    at = len(w.out) - 4                  # the points' start, 4-aligned
    words, fields, time = _point_record(j)
    rec = np.zeros((count, words), dtype='<f8')
    u = rec.view('<u4')
    first = (at & 7) >> 2
    for (word, n), values in zip(fields, (pos, velocities, accelerations,
                                          effort)):
        u[:, 2 * word] = n
        rec[:, word + 1:word + 1 + n] = values
    if first:                            # the first count, then no pad
        u[0, :2] = (0, j)
    t = np.asarray(times_ns, dtype=np.int64)
    u[:, 2 * time] = (t // 1_000_000_000).astype('<i4').view('<u4')
    u[:, 2 * time + 1] = t % 1_000_000_000
    body = rec.tobytes()
    w.out += body[4:] if first else body
    return w.done()


def encode_clock(ns):
    """Write a ``rosgraph_msgs/Clock`` as CDR bytes (little endian)."""
    w = _Writer()
    w.stamp(ns)
    return w.done()


_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')


def type_name(msg_type):
    """``'pkg/msg/Type'`` of a message class, instance or type name."""
    if isinstance(msg_type, str):
        m = _TYPE_NAME.match(msg_type)
        if not m:
            raise ValueError('not a message type name: %r' % msg_type)
        return '%s/msg/%s' % m.groups()
    cls = msg_type if isinstance(msg_type, type) else type(msg_type)
    return '%s/msg/%s' % (cls.__module__.split('.')[0], cls.__name__)


#: Type name -> decoder, for the types read from bytes.
DECODERS = {'sensor_msgs/msg/JointState': decode_joint_state,
            'std_msgs/msg/Float64MultiArray': decode_multiarray,
            'trajectory_msgs/msg/JointTrajectory': decode_joint_trajectory,
            'rosgraph_msgs/msg/Clock': decode_clock}


def decoder_for(msg_type):
    """Return the reader of a message type (class or name), or None."""
    return DECODERS.get(type_name(msg_type))
