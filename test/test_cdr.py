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
The loop's own CDR reader and writer against rclpy's serializer.

Every decoded field equals what rclpy deserializes, every encoded message
deserializes (rclpy) to the message it describes, over random messages of
every shape (empty sequences, odd string lengths, NaN, many joints); and
truncated, corrupted or random bytes only ever raise InterfaceError.
"""

import struct

from ff_snap_ros.wire import cdr
from ff_snap_ros.core.errors import InterfaceError
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, \
    MultiArrayLayout


def _text(rng):
    n = int(rng.integers(0, 14))
    return ''.join(rng.choice(list('abcxyz_019/äπ'), n))


def _doubles(rng):
    n = int(rng.choice([0, 1, 2, 3, 7]))
    v = rng.normal(size=n) * 10.0 ** rng.integers(-12, 12)
    if n and rng.random() < 0.2:
        v[0] = np.nan
    return v.tolist()


def random_joint_state(rng):
    m = JointState()
    m.header.stamp.sec = int(rng.integers(-2 ** 31, 2 ** 31))
    m.header.stamp.nanosec = int(rng.integers(0, 10 ** 9))
    m.header.frame_id = _text(rng)
    m.name = [_text(rng) for _ in range(int(rng.integers(0, 5)))]
    m.position = _doubles(rng)
    m.velocity = _doubles(rng)
    m.effort = _doubles(rng)
    return m


def random_multiarray(rng):
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=_text(rng),
                                        size=int(rng.integers(0, 2 ** 32)),
                                        stride=int(rng.integers(0, 2 ** 32)))
                    for _ in range(int(rng.integers(0, 5)))]
    m.layout.data_offset = int(rng.integers(0, 2 ** 32))
    m.data = _doubles(rng) * int(rng.integers(1, 30))
    return m


def same(a, b):
    return np.array_equal(np.asarray(a, float), np.asarray(b, float),
                          equal_nan=True)


def check_joint_state(v, m):
    assert (v.header.stamp.sec, v.header.stamp.nanosec) == \
        (m.header.stamp.sec, m.header.stamp.nanosec)
    assert v.header.frame_id == m.header.frame_id
    assert v.name == list(m.name)
    for f in ('position', 'velocity', 'effort'):
        assert same(getattr(v, f), getattr(m, f)), f


def check_multiarray(v, m):
    assert [(d.label, d.size, d.stride) for d in v.layout.dim] == \
        [(d.label, d.size, d.stride) for d in m.layout.dim]
    assert v.layout.data_offset == m.layout.data_offset
    assert same(v.data, m.data)


def test_joint_state_both_ways():
    for seed in range(300):
        _joint_state_both_ways(np.random.default_rng(seed))


def _joint_state_both_ways(rng):
    m = random_joint_state(rng)
    check_joint_state(cdr.decode_joint_state(serialize_message(m)), m)
    data = cdr.encode_joint_state(
        m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec,
        m.header.frame_id, m.name, m.position, m.velocity, m.effort)
    assert len(data) % 4 == 0
    back = deserialize_message(data, JointState)
    check_joint_state(cdr.decode_joint_state(data), back)
    check_joint_state(cdr.decode_joint_state(data), m)


def test_multiarray_both_ways():
    for seed in range(300):
        _multiarray_both_ways(np.random.default_rng(seed))


def _multiarray_both_ways(rng):
    m = random_multiarray(rng)
    check_multiarray(cdr.decode_multiarray(serialize_message(m)), m)
    data = cdr.encode_multiarray(
        [(d.label, d.size, d.stride) for d in m.layout.dim],
        m.layout.data_offset, m.data)
    check_multiarray(cdr.decode_multiarray(data),
                     deserialize_message(data, Float64MultiArray))


def test_clock_both_ways():
    for ns in (0, 5_000_000, 1797316080_412852923):
        data = cdr.encode_clock(ns)
        back = deserialize_message(data, Clock)
        assert back.clock.sec * 10 ** 9 + back.clock.nanosec == ns
        v = cdr.decode_clock(serialize_message(back)).clock
        assert v.sec * 10 ** 9 + v.nanosec == ns


def _big_endian_joint_state(stamp, frame, names, position):
    out = bytearray(b'\x00\x00\x00\x00')

    def align(n):
        out.extend(bytes(-(len(out) - 4) % n))

    def u32(v):
        align(4)
        out.extend(struct.pack('>I', v))

    def string(s):
        raw = s.encode() + b'\x00'
        u32(len(raw))
        out.extend(raw)
    u32(stamp[0])
    u32(stamp[1])
    string(frame)
    u32(len(names))
    for n in names:
        string(n)
    u32(len(position))
    if position:
        align(8)
        out.extend(struct.pack('>%dd' % len(position), *position))
    u32(0)
    u32(0)
    return bytes(out)


def test_big_endian_is_read():
    v = cdr.decode_joint_state(_big_endian_joint_state(
        (7, 5_000_000), 'a1b2c3d4e5f6', ['j1', 'joint_two'], [1.5, -2.25]))
    assert (v.header.stamp.sec, v.header.stamp.nanosec) == (7, 5_000_000)
    assert v.header.frame_id == 'a1b2c3d4e5f6'
    assert v.name == ['j1', 'joint_two']
    assert v.position.tolist() == [1.5, -2.25]
    assert v.velocity.size == 0 and v.effort.size == 0


@pytest.mark.parametrize('kind', ['joint_state', 'multiarray'])
def test_broken_bytes_only_raise_interface_errors(kind):
    rng = np.random.default_rng(7)
    decode = cdr.decode_joint_state if kind == 'joint_state' \
        else cdr.decode_multiarray
    make = random_joint_state if kind == 'joint_state' else random_multiarray
    for _ in range(300):
        good = bytearray(serialize_message(make(rng)))
        cut = bytes(good[:int(rng.integers(0, len(good)))])
        flip = bytearray(good)
        for _ in range(int(rng.integers(1, 6))):
            flip[int(rng.integers(4, len(flip)))] = int(rng.integers(256))
        noise = bytes(b'\x00\x01\x00\x00') + rng.bytes(
            int(rng.integers(0, 200)))
        for data in (cut, bytes(flip), noise):
            try:
                decode(data)
            except InterfaceError:
                pass


def test_a_huge_count_is_refused_before_allocating():
    data = b'\x00\x01\x00\x00' + struct.pack('<IIIII', 1, 2, 1, 0,
                                             0xFFFFFFFF)
    with pytest.raises(InterfaceError, match='cannot fit'):
        cdr.decode_joint_state(data)
    with pytest.raises(InterfaceError, match='encapsulation'):
        cdr.decode_joint_state(b'\x00\x03\x00\x00' + bytes(40))
    with pytest.raises(InterfaceError, match='truncated'):
        cdr.decode_multiarray(b'\x00\x01\x00\x00\x01\x00')


def test_the_wire_packers_send_the_packed_messages():
    """layouts.wire_* write what pack_* (+ set_epoch) build."""
    from ff_snap_ros.wire import layouts as itf
    names = ['j1', 'joint_two', 'z']
    for field in ('position', 'effort'):
        want = itf.set_epoch(itf.pack_joint_values(
            names, 17, 5_000_000, [1.0, -2.0, 1e-300], field), 'a1b2c3d4e5f6')
        got = deserialize_message(itf.wire_joint_values(
            names, 17, 5_000_000, [1.0, -2.0, 1e-300], field,
            epoch='a1b2c3d4e5f6'), JointState)
        assert got == want
    assert deserialize_message(itf.wire_command([0.5, -1.5]),
                               Float64MultiArray) == itf.pack_command(
        [0.5, -1.5])
    got = deserialize_message(itf.wire_clock(12_345_000_000_005), Clock)
    assert (got.clock.sec, got.clock.nanosec) == (12_345, 5)


def test_the_per_sample_template_writes_rclpy_s_bytes():
    """
    encode_joint_values (one field from a stream's template) is exact.

    Random streams (names of any length, frame_ids whose length moves the
    alignment, 0-7 joints, each field, stamps of either sign, a stream
    seen again after others) give the same JointState as rclpy reads it
    (rclpy's own bytes hold uninitialised padding, so the
    message read back is compared), and encode_joint_state's bytes.
    """
    rng = np.random.default_rng(5)
    streams = []
    for _ in range(40):
        n = int(rng.integers(0, 8))
        names = ['j' * int(rng.integers(1, 9)) + str(i) for i in range(n)]
        frame = 'f' * int(rng.integers(0, 14))
        streams.append((frame, names, str(rng.choice(
            ['position', 'velocity', 'effort']))))
    for i in range(400):
        frame, names, field = streams[int(rng.integers(len(streams)))]
        values = rng.normal(size=len(names)) * 10.0 ** rng.integers(-300,
                                                                    300)
        ns = int(rng.integers(-2 ** 60, 2 ** 60))    # sec within int32
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns,
                                                            1_000_000_000)
        m.header.frame_id = frame
        m.name = names
        setattr(m, field, values.tolist())
        data = cdr.encode_joint_values(ns, frame, names, field,
                                       values if i % 2 else values.tolist())
        assert data == cdr.encode_joint_state(ns, frame, names,
                                              **{field: values})
        assert deserialize_message(data, JointState) == m


def test_a_view_unpacks_like_its_message():
    """The unpacking and validation of interfaces take views unchanged."""
    from ff_snap_ros.wire import layouts as itf
    names = ['a', 'b']
    m = itf.set_epoch(itf.pack_joint_values(names[::-1], 4, 5_000_000,
                                            [1.0, 2.0]), 'a1b2c3d4e5f6')
    v = cdr.decode_joint_state(serialize_message(m))
    k, y = itf.unpack_joint_values(v, names, 5_000_000)
    assert k == 4 and y.tolist() == [2.0, 1.0] and y.flags.writeable
    assert itf.epoch_of(v) == itf.epoch_of(m) == 'a1b2c3d4e5f6'
    vals = np.arange(2 * 20 * 2 * 3, dtype=float).reshape(40, 2, 3)
    f = itf.pack_fine(names, 9, 5_000_000, 250_000, vals, 'compact',
                      'a1b2c3d4e5f6')
    fv = cdr.decode_multiarray(serialize_message(f))
    assert itf.epoch_of(fv) == 'a1b2c3d4e5f6'
    for got, want in zip(itf.unpack_fine(fv, names, 5_000_000, 250_000, 3),
                         itf.unpack_fine(f, names, 5_000_000, 250_000, 3)):
        assert np.array_equal(got, want)
    bad = bytearray(serialize_message(itf.pack_command([np.nan])))
    with pytest.raises(InterfaceError, match='non-finite'):
        itf.unpack_command(cdr.decode_multiarray(bytes(bad)), 1)


def test_streams_that_share_their_first_bytes_are_told_apart():
    """The remembered frame_id/names of a stream are compared in full."""
    for names in (['joint_long_name_1', 'b'], ['joint_long_name_2', 'b'],
                  ['joint_long_name_1', 'c'], ['joint_long_name_1', 'b']):
        for k in range(3):
            m = JointState()
            m.header.stamp.sec = k
            m.header.frame_id = 'a1b2c3d4e5f6'
            m.name = names
            m.position = [float(k), -1.0]
            for data in (serialize_message(m), cdr.encode_joint_state(
                    k * 10 ** 9, m.header.frame_id, names, m.position)):
                check_joint_state(cdr.decode_joint_state(data), m)


def test_joint_trajectory_both_ways():
    """The reference's type: rclpy's bytes read, ours deserialized."""
    from ff_snap_ros.wire import layouts as itf
    from trajectory_msgs.msg import JointTrajectory
    rng = np.random.default_rng(11)
    for p, j in ((1, 1), (9, 1), (16, 6), (3, 2)):
        states = rng.normal(size=(p, j, 5))
        names = ['joint%d' % i for i in range(j)]
        want = itf.set_epoch(itf.pack_reference(names, 40, 5_000_000,
                                                states), 'a1b2c3d4e5f6')
        data = itf.wire_reference(names, 40, 5_000_000, states,
                                  'a1b2c3d4e5f6')
        assert deserialize_message(data, JointTrajectory) == want
        for raw in (data, serialize_message(want)):
            v = cdr.decode_joint_trajectory(raw)
            assert itf.epoch_of(v) == 'a1b2c3d4e5f6'
            k0, got = itf.unpack_reference(v, names[::-1], 5_000_000)
            assert k0 == 40 and np.array_equal(got, states[:, ::-1])
    fine = itf.pack_fine(['a'], 3, 5_000_000, 250_000,
                         rng.normal(size=(20, 1, 3)), 'trajectory', 'e')
    v = cdr.decode_joint_trajectory(serialize_message(fine))
    for got, ref in zip(itf.unpack_fine(v, ['a'], 5_000_000, 250_000, 3),
                        itf.unpack_fine(fine, ['a'], 5_000_000, 250_000, 3)):
        assert np.array_equal(got, ref)
    good = serialize_message(want)
    for n in range(0, len(good), 7):
        try:
            cdr.decode_joint_trajectory(good[:n])
        except InterfaceError:
            pass


def _trajectory(rng, j, p, uniform=True):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    m = JointTrajectory()
    m.header.stamp.sec = int(rng.integers(-2 ** 31, 2 ** 31))
    m.header.stamp.nanosec = int(rng.integers(0, 10 ** 9))
    m.header.frame_id = 'f' * int(rng.integers(0, 14))   # moves alignment
    m.joint_names = ['n' * int(rng.integers(1, 6)) for _ in range(j)]
    for _ in range(p):
        pt = JointTrajectoryPoint()
        pt.positions = rng.normal(size=j).tolist()
        pt.velocities = rng.normal(size=j).tolist()
        pt.accelerations = rng.normal(size=j).tolist()
        pt.effort = rng.normal(size=2 * j).tolist()
        pt.time_from_start.sec = int(rng.integers(-2 ** 31, 2 ** 31))
        pt.time_from_start.nanosec = int(rng.integers(0, 2 ** 32))
        m.points.append(pt)
    if not uniform:          # one field of one point of another length
        pt = m.points[int(rng.integers(p))]
        field = str(rng.choice(['positions', 'velocities', 'accelerations',
                                'effort']))
        n = len(getattr(pt, field))
        setattr(pt, field, rng.normal(size=int(rng.choice(
            [x for x in range(0, 2 * j + 3) if x != n]))).tolist())
    return m


def test_uniform_points_are_read_and_written_at_once_exactly():
    """
    The reference's points as one record array: the same as point by point.

    Uniform trajectories (every point J, J, J, 2J values; J 1-7, 1-20
    points, frame_ids that move the points' alignment, times of any sign
    and nanoseconds beyond 1e9) from rclpy's serializer are read at once
    (``arrays``) with the values rclpy reads; their ``points`` are built
    to match.  One odd field anywhere makes the reader go point by point,
    with the same result.  encode_uniform_trajectory writes
    encode_joint_trajectory's bytes.  unpack_reference gives the same on
    both paths, and the same error where a time is off the grid.
    """
    from ff_snap_ros.wire import layouts as itf
    from trajectory_msgs.msg import JointTrajectory
    rng = np.random.default_rng(23)

    def check(v, m):
        assert len(v.points) == len(m.points)
        for a, b in zip(v.points, m.points):
            for f in ('positions', 'velocities', 'accelerations', 'effort'):
                assert np.array_equal(getattr(a, f), getattr(b, f)), f
            assert (a.time_from_start.sec, a.time_from_start.nanosec) == (
                b.time_from_start.sec, b.time_from_start.nanosec)
    for _ in range(200):
        j, p = int(rng.integers(1, 8)), int(rng.integers(1, 21))
        m = _trajectory(rng, j, p)
        v = cdr.decode_joint_trajectory(serialize_message(m))
        assert v.arrays is not None
        check(v, m)
        ours = cdr.encode_uniform_trajectory(
            itf.stamp_ns(m.header.stamp), m.header.frame_id, m.joint_names,
            [pt.positions for pt in m.points],
            [pt.velocities for pt in m.points],
            [pt.accelerations for pt in m.points],
            [pt.effort for pt in m.points],
            [itf.duration_ns(pt.time_from_start) for pt in m.points])
        want = deserialize_message(ours, JointTrajectory)
        assert itf.stamp_ns(want.header.stamp) == itf.stamp_ns(
            m.header.stamp)
        check(cdr.decode_joint_trajectory(ours), want)
        assert ours == cdr.encode_joint_trajectory(
            itf.stamp_ns(m.header.stamp), m.header.frame_id, m.joint_names,
            [(pt.positions, pt.velocities, pt.accelerations, pt.effort,
              itf.duration_ns(pt.time_from_start)) for pt in m.points])
        odd = _trajectory(rng, j, p, uniform=False)
        v = cdr.decode_joint_trajectory(serialize_message(odd))
        assert v.arrays is None
        check(v, odd)
    for j, p in ((1, 9), (6, 16), (2, 2)):
        states = rng.normal(size=(p, j, 5))
        names = ['j%d' % i for i in range(j)]
        data = itf.wire_reference(names, 40, 5_000_000, states, 'ab' * 6)
        fast = cdr.decode_joint_trajectory(data)
        slow = cdr.decode_joint_trajectory(data)
        slow.points                                     # built, then:
        slow.arrays = None                              # point by point
        for order in (names, names[::-1]):
            a = itf.unpack_reference(fast, order, 5_000_000)
            b = itf.unpack_reference(slow, order, 5_000_000)
            assert a[0] == b[0] == 40 and np.array_equal(a[1], b[1])
        for bad in (5_000_001, 2_500_000):              # times off the grid
            msgs = []
            for v in (fast, slow):
                with pytest.raises(InterfaceError) as err:
                    itf.unpack_reference(v, names, bad)
                msgs.append(str(err.value))
            assert msgs[0] == msgs[1]
    with pytest.raises(ValueError):
        cdr.encode_uniform_trajectory(0, '', [], np.zeros((1, 0)),
                                      np.zeros((1, 0)), np.zeros((1, 0)),
                                      np.zeros((1, 0)), [0])


@pytest.mark.parametrize('field', ['position', 'effort'])
def test_a_stream_reads_only_its_learnt_layout(field):
    """
    A JointStateStream reads the stamp and values of its layout only.

    Another frame_id, names, field, count or length, a non-finite value,
    or bytes of another encapsulation return None (the full path decides).
    """
    def wire(ns, values, frame='a1b2c3d4e5f6', names=('j1', 'j2'),
             fld=field):
        return cdr.encode_joint_state(ns, frame, names, **{fld: values})

    stream = cdr.JointStateStream()
    assert stream.read(wire(5, [1.0, 2.0])) is None       # nothing learnt
    assert stream.learn(wire(5, [1.0, 2.0]), field, 2)
    assert stream.frame_id == 'a1b2c3d4e5f6'
    assert stream.read(wire(3_000_000_007, [-0.5, 7e300])) == (
        3_000_000_007, (-0.5, 7e300))
    other = 'effort' if field == 'position' else 'position'
    for data in (wire(5, [1.0, 2.0], frame='a1b2c3d4e5f7'),
                 wire(5, [1.0, 2.0], names=('j2', 'j1')),
                 wire(5, [1.0, 2.0], fld=other),
                 wire(5, [1.0]), wire(5, [1.0, 2.0, 3.0]),
                 wire(5, [1.0, float('nan')]), wire(5, [float('inf'), 1.0]),
                 wire(5, [1.0, 2.0]) + b'\0\0\0\0',
                 b'\x00\x00' + wire(5, [1.0, 2.0])[2:]):
        assert stream.read(data) is None
    # A layout with values in two fields is not one to read fast.
    both = cdr.encode_joint_state(5, '', ['j1'], [1.0], [], [2.0])
    assert not cdr.JointStateStream().learn(both, field, 1)


@pytest.mark.parametrize('layout', ['compact', 'trajectory'])
@pytest.mark.parametrize('d', [1, 3])
def test_the_fine_grid_bytes_are_the_packed_message(layout, d):
    """layouts.wire_fine writes what pack_fine builds (both layouts)."""
    from ff_snap_ros.wire import layouts as itf
    names = ['j1', 'joint_two']
    values = np.random.default_rng(d).standard_normal((2 * 4, 2, d))
    want = itf.pack_fine(names, 9, 5_000_000, 1_250_000, values, layout,
                         'a1b2c3d4e5f6')
    got = deserialize_message(itf.wire_fine(
        names, 9, 5_000_000, 1_250_000, values, layout, 'a1b2c3d4e5f6'),
        itf.FINE_TYPES[layout])
    assert got == want


def test_the_command_reader_takes_exactly_the_flat_layout():
    """
    interfaces.command_reader: what unpack_command gives, or None.

    None (the full path) for anything but a flat command of the reader's
    length in little-endian CDR: another count, a layout, a data_offset,
    non-finite values, big-endian bytes, truncated or padded bytes.
    """
    from ff_snap_ros.wire import layouts as itf
    rng = np.random.default_rng(9)
    for joints in (1, 2, 6, 16):
        read = itf.command_reader(joints)
        for _ in range(50):
            u = rng.normal(size=joints) * 10.0 ** rng.integers(-300, 300)
            got = read(itf.wire_command(u))
            want = itf.unpack_command(deserialize_message(
                itf.wire_command(u), Float64MultiArray), joints)
            assert got.dtype == float
            np.testing.assert_array_equal(got, want)
        u = np.ones(joints)
        good = itf.wire_command(u)
        bad_values = np.array(u)
        bad_values[-1] = np.nan
        laid_out = serialize_message(Float64MultiArray(
            layout=MultiArrayLayout(dim=[MultiArrayDimension(
                label='x', size=joints, stride=joints)]), data=u.tolist()))
        offset = cdr.encode_multiarray((), 1, u)
        big = b'\x00\x00\x00\x00' + good[4:]
        for data in (itf.wire_command(np.ones(joints + 1)),
                     itf.wire_command(bad_values), laid_out, offset, big,
                     good[:-1], good + bytes(4), b''):
            assert read(data) is None
    with pytest.raises(ValueError):
        cdr.flat_multiarray_reader(0)
    for n in list(range(0, 20)) * 3:         # the writer: the same bytes
        u = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300)
        assert cdr.encode_flat_multiarray(u) == cdr.encode_multiarray(
            (), 0, u) == cdr.encode_flat_multiarray(u.tolist())
