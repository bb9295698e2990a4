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


"""Message layouts without DDS: pack, unpack and validation."""

from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core.errors import InterfaceError
import numpy as np
import pytest

TS_NS = 5_000_000
H_NS = 250_000
NAMES = ['a', 'b']


def states(p=3, j=2):
    rng = np.random.default_rng(1)
    return rng.standard_normal((p, j, itf.STATE_WIDTH))


def test_period_ns_exact_and_refused():
    assert itf.period_ns(5e-3) == TS_NS
    assert itf.period_ns(0.00025) == H_NS
    for bad in (0.0, -1.0, float('nan'), float('inf'), 1e-10 / 3, 'x'):
        with pytest.raises(ValueError):
            itf.period_ns(bad)


def test_index_of_and_stamps():
    assert itf.index_of(7 * TS_NS, TS_NS) == 7
    with pytest.raises(InterfaceError, match='not on the'):
        itf.index_of(7 * TS_NS + 1, TS_NS)
    t = itf.to_time(3_123_456_789)
    assert (t.sec, t.nanosec) == (3, 123_456_789)
    assert itf.stamp_ns(t) == 3_123_456_789


def test_name_permutation():
    assert itf.name_permutation(['a', 'b'], NAMES) is None
    np.testing.assert_array_equal(itf.name_permutation(['b', 'a'], NAMES),
                                  [1, 0])
    for bad in (['a'], ['a', 'c'], ['a', 'a'], ['a', 'b', 'c']):
        with pytest.raises(InterfaceError, match='do not match'):
            itf.name_permutation(bad, NAMES)


def test_reference_round_trip_and_reordered_names():
    x = states()
    msg = itf.pack_reference(NAMES, 11, TS_NS, x)
    k0, got = itf.unpack_reference(msg, NAMES, TS_NS)
    assert k0 == 11
    np.testing.assert_array_equal(got, x)
    # The same samples with the joints in the other order.
    k0, got = itf.unpack_reference(msg, ['b', 'a'], TS_NS)
    np.testing.assert_array_equal(got, x[:, ::-1])


@pytest.mark.parametrize('damage,reason', [
    (lambda m: setattr(m, 'points', []), 'no points'),
    (lambda m: m.points[1].positions.pop(), 'expected 2 positions'),
    (lambda m: setattr(m.points[0], 'effort', [0.0] * 3), 'effort'),
    (lambda m: setattr(m.points[2].time_from_start, 'nanosec', 1),
     'time_from_start'),
    (lambda m: setattr(m.header.stamp, 'nanosec', 17), 'not on the'),
    (lambda m: m.points[0].velocities.__setitem__(1, float('nan')),
     'non-finite'),
    (lambda m: setattr(m, 'joint_names', ['a', 'x']), 'do not match'),
])
def test_reference_validation(damage, reason):
    msg = itf.pack_reference(NAMES, 0, TS_NS, states())
    damage(msg)
    with pytest.raises(InterfaceError, match=reason):
        itf.unpack_reference(msg, NAMES, TS_NS)


def test_fine_round_trip_packer_and_derivatives():
    vals = np.arange(20 * 2 * 3, dtype=float).reshape(20, 2, 3)
    msg = itf.pack_fine(NAMES, 4, TS_NS, H_NS, vals[:, :, 0])
    k, got = itf.unpack_fine(msg, NAMES, TS_NS, H_NS)
    assert k == 4
    np.testing.assert_array_equal(got, vals[:, :, 0])
    packer = itf.FinePacker(NAMES, TS_NS, H_NS)
    (msg,) = packer.add(9, vals)
    k, got = itf.unpack_fine(msg, ['b', 'a'], TS_NS, H_NS, derivatives=3)
    assert k == 9
    np.testing.assert_array_equal(got, vals[:, ::-1, :])
    # Positions alone do not satisfy a three-derivative reader.
    msg = itf.pack_fine(NAMES, 4, TS_NS, H_NS, vals[:, :, 0])
    with pytest.raises(InterfaceError, match='velocities'):
        itf.unpack_fine(msg, NAMES, TS_NS, H_NS, derivatives=3)


@pytest.mark.parametrize('layout', sorted(itf.FINE_TYPES))
def test_fine_layouts_carry_the_same_values(layout):
    """Both layouts, P periods a message: equal values, order, epoch."""
    vals = np.random.default_rng(3).normal(size=(3 * 20, 2, 3))
    msg = itf.pack_fine(NAMES, 7, TS_NS, H_NS, vals, layout, 'abcdef012345')
    assert isinstance(msg, itf.FINE_TYPES[layout])
    assert itf.fine_periods(msg, 20) == 3
    assert itf.epoch_of(msg) == 'abcdef012345'
    k, got = itf.unpack_fine(msg, NAMES, TS_NS, H_NS, derivatives=3)
    assert k == 7
    np.testing.assert_array_equal(got, vals)
    k, got = itf.unpack_fine(msg, ['b', 'a'], TS_NS, H_NS)
    np.testing.assert_array_equal(got, vals[:, ::-1, 0])
    with pytest.raises(InterfaceError, match='at most 2 periods'):
        itf.unpack_fine(msg, NAMES, TS_NS, H_NS, max_periods=2)
    assert itf.epoch_of(itf.set_epoch(msg, '')) == ''


def test_compact_layout_is_labelled():
    """The compact layout describes itself (docs/interfaces.md)."""
    msg = itf.pack_fine(NAMES, 5, TS_NS, H_NS, np.zeros((40, 2, 1)),
                        'compact')
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert dims == [('sample', 2, 80), ('point', 20, 40),
                    ('joint:a,b', 2, 2), ('field:position', 1, 1)]
    assert msg.layout.data_offset == itf.COMPACT_HEADER
    assert list(msg.data[:3]) == [5.0, TS_NS, 0.0]
    # A foreign frame_id (a robot's joint_states) stands for one id in both
    # layouts, so that epochs compare equal across them.
    foreign = itf.pack_fine(NAMES, 5, TS_NS, H_NS, np.zeros((20, 2)),
                            'compact', 'base_link')
    state = itf.set_epoch(itf.pack_joint_values(NAMES, 5, TS_NS, [0, 0]),
                          'base_link')
    assert itf.epoch_of(foreign) == itf.epoch_of(state) != ''
    assert len(itf.epoch_of(foreign)) == 12


def test_a_loop_frame_carries_the_epoch_and_the_writers_timing():
    """docs/interfaces.md, "Loop timing": epoch, then ts, mode, D."""
    epoch = 'a1b2c3d4e5f6'
    frame = itf.loop_frame(epoch, {'actuation_delay': 0, 'mode': 'lockstep',
                                   'ts': TS_NS})
    assert frame == epoch + ';ts=5000000;mode=lockstep;actuation_delay=0'
    assert itf.epoch_id(frame) == epoch and itf.is_loop_epoch(frame)
    assert itf.frame_timing(frame) == {'ts': TS_NS, 'mode': 'lockstep',
                                       'actuation_delay': 0}
    state = itf.set_epoch(itf.pack_joint_values(NAMES, 5, TS_NS, [0, 0]),
                          frame)
    assert itf.epoch_of(state) == epoch
    assert itf.writer_says(state) == (itf.frame_timing(frame), NAMES)
    # The compact fine grid: its epoch as before, its ts from the header.
    fine = itf.pack_fine(NAMES[::-1], 5, TS_NS, H_NS, np.zeros((20, 2)),
                         'compact', frame)
    assert itf.epoch_of(fine) == epoch
    assert itf.writer_says(fine) == ({'ts': TS_NS}, ['b', 'a'])
    # A bare epoch, a foreign frame_id and none say nothing of the timing.
    for text in (epoch, 'base_link', '', 'base_link;ts=5'):
        assert itf.frame_timing(text) is None
    assert itf.epoch_id('base_link;ts=5') not in ('base_link', '')
    assert not itf.is_loop_epoch(';ts=5000000')
    assert itf.epoch_id(';ts=5000000') == ''
    # A malformed compact message says nothing (its reader refuses it).
    fine.layout.dim = []
    assert itf.writer_says(fine) == (None, None)


def test_packer_batches_whole_periods_of_one_epoch():
    packer = itf.FinePacker(NAMES, TS_NS, H_NS, 'compact', batch=4)
    one = np.zeros((20, 2))
    msgs = []
    for k in range(6):
        msgs += packer.add(k, one + k, 'a' * 12)
    msgs += packer.add(9, one + 9, 'a' * 12)       # a gap closes a message
    msgs += packer.add(10, one, 'b' * 12)          # and so does an epoch
    msgs += packer.flush()
    got = [(itf.unpack_fine(m, NAMES, TS_NS, H_NS)[0],
            itf.fine_periods(m, 20), itf.epoch_of(m)) for m in msgs]
    assert got == [(0, 4, 'a' * 12), (4, 2, 'a' * 12), (9, 1, 'a' * 12),
                   (10, 1, 'b' * 12)]
    k, v = itf.unpack_fine(msgs[1], NAMES, TS_NS, H_NS)
    np.testing.assert_array_equal(v[:, 0], np.repeat([4.0, 5.0], 20))
    assert packer.flush() == []


@pytest.mark.parametrize('damage,reason', [
    (lambda m: m.points.pop(), 'multiple of 20 points'),
    (lambda m: setattr(m, 'points', []), 'at least one period'),
    (lambda m: setattr(m.points[3].time_from_start, 'nanosec', 1),
     'time_from_start'),
    (lambda m: m.points[5].positions.append(0.0), 'expected 2 positions'),
    (lambda m: m.points[5].positions.__setitem__(0, float('inf')),
     'non-finite'),
])
def test_fine_validation(damage, reason):
    msg = itf.pack_fine(NAMES, 0, TS_NS, H_NS, np.zeros((20, 2)))
    damage(msg)
    with pytest.raises(InterfaceError, match=reason):
        itf.unpack_fine(msg, NAMES, TS_NS, H_NS)


def _set(m, i, v):
    m.data[i] = v


@pytest.mark.parametrize('damage,reason', [
    (lambda m: m.layout.dim.pop(), '4 dimensions'),
    (lambda m: setattr(m.layout.dim[1], 'size', 19), 'sizes'),
    (lambda m: setattr(m.layout.dim[0], 'stride', 1), 'strides'),
    (lambda m: setattr(m.layout.dim[3], 'label', 'field:effort'), 'labels'),
    (lambda m: setattr(m.layout.dim[2], 'label', 'joint:a,c'),
     'do not match'),
    (lambda m: setattr(m.layout, 'data_offset', 0), 'data_offset'),
    (lambda m: m.data.pop(), 'values'),
    (lambda m: _set(m, 0, 0.5), 'whole sample index'),
    (lambda m: _set(m, 1, 1e6), 'Ts'),
    (lambda m: _set(m, 5, float('nan')), 'non-finite'),
    (lambda m: setattr(m.layout.dim[0], 'size', 10 ** 9), 'periods'),
])
def test_compact_fine_validation(damage, reason):
    msg = itf.pack_fine(NAMES, 0, TS_NS, H_NS, np.zeros((20, 2)), 'compact')
    damage(msg)
    with pytest.raises(InterfaceError, match=reason):
        itf.unpack_fine(msg, NAMES, TS_NS, H_NS, max_periods=200)


def test_joint_values_round_trip_and_validation():
    msg = itf.pack_joint_values(NAMES, 3, TS_NS, [1.5, -2.5], 'effort')
    assert list(msg.position) == []
    k, v = itf.unpack_joint_values(msg, ['b', 'a'], TS_NS, 'effort')
    assert k == 3
    np.testing.assert_array_equal(v, [-2.5, 1.5])
    with pytest.raises(InterfaceError, match='expected 2 position'):
        itf.unpack_joint_values(msg, NAMES, TS_NS, 'position')
    msg.effort[0] = float('nan')
    with pytest.raises(InterfaceError, match='non-finite'):
        itf.unpack_joint_values(msg, NAMES, TS_NS, 'effort')


def test_command_round_trip_and_validation():
    msg = itf.pack_command([0.25, -1.0])
    assert list(msg.layout.dim) == []
    np.testing.assert_array_equal(itf.unpack_command(msg, 2), [0.25, -1.0])
    with pytest.raises(InterfaceError, match='3 values'):
        itf.unpack_command(msg, 3)
    msg.data = [0.0, float('nan')]
    with pytest.raises(InterfaceError, match='non-finite'):
        itf.unpack_command(msg, 2)


def plugin_command(names, effort, stamp_ns=1_700_000_000_123_456_789):
    """Build a command as joint_state_topic_hardware_interface's write() does."""
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.header.stamp = itf.to_time(stamp_ns)
    msg.name = list(names)
    msg.effort = list(effort)
    return msg


def test_joint_command_in_the_plugin_order():
    msg = plugin_command(['b', 'a'], [0.5, -0.25])
    stamp, u = itf.unpack_joint_command(msg, NAMES)
    assert stamp == 1_700_000_000_123_456_789        # off the grid: fine
    np.testing.assert_array_equal(u, [-0.25, 0.5])
    nan = float('nan')
    assert itf.unpack_joint_command(plugin_command(NAMES, [nan, nan]),
                                    NAMES)[1] is None  # not written yet


@pytest.mark.parametrize('names,effort,extra,reason', [
    (['a', 'c'], [0.0, 0.0], {}, 'do not match'),
    (['a'], [0.0], {}, 'do not match'),
    (['a', 'a'], [0.0, 0.0], {}, 'do not match'),
    (['a', 'b', 'c'], [0.0] * 3, {}, 'do not match'),
    (NAMES, [0.0], {}, 'expected 2 effort'),
    (NAMES, [0.0, 0.0, 0.0], {}, 'expected 2 effort'),
    (NAMES, [0.0, float('nan')], {}, 'non-finite'),
    (NAMES, [float('inf'), 0.0], {}, 'non-finite'),
    (NAMES, [0.0, 0.0], {'position': [0.0, 0.0]}, 'only effort'),
    (NAMES, [], {'velocity': [0.0, 0.0]}, 'only effort'),
])
def test_joint_command_validation(names, effort, extra, reason):
    msg = plugin_command(names, effort)
    for field, vals in extra.items():
        setattr(msg, field, vals)
    with pytest.raises(InterfaceError, match=reason):
        itf.unpack_joint_command(msg, NAMES)


def test_hardware_state_fills_the_given_fields_for_every_name():
    msg = itf.pack_hardware_state(NAMES, 4, TS_NS, {
        'position': [1.0, 2.0], 'velocity': [0.1, 0.2]})
    assert itf.stamp_ns(msg.header.stamp) == 4 * TS_NS
    assert list(msg.name) == NAMES and list(msg.effort) == []
    assert list(msg.velocity) == [0.1, 0.2]
    for field, vals, reason in (('acceleration', [0.0, 0.0], 'one of'),
                                ('effort', [0.0], 'must have 2'),
                                ('effort', [0.0, float('nan')],
                                 'non-finite')):
        with pytest.raises(InterfaceError, match=reason):
            itf.pack_hardware_state(NAMES, 0, TS_NS, {field: vals})


def test_interface_errors_are_value_errors_of_their_own_type():
    assert issubclass(InterfaceError, ValueError)
    assert itf.InterfaceError is InterfaceError


def test_controller_trajectory_round_trip_and_validation():
    rng = np.random.default_rng(2)
    fields = rng.standard_normal((4, 6, 2))
    times = np.array([0, 4_999_000, 5_000_000, 9_999_000, 10_000_000,
                      14_999_000])
    msg = itf.pack_controller_trajectory(NAMES, 7 * TS_NS + 1_000_000, times,
                                         *fields)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 36_000_000)
    assert msg.points[1].time_from_start.nanosec == 4_999_000
    assert len(msg.points[0].effort) == 2
    stamp, t, *got = itf.unpack_controller_trajectory(msg, ['b', 'a'])
    assert stamp == 36_000_000
    np.testing.assert_array_equal(t, times)
    for g, f in zip(got, fields):
        np.testing.assert_array_equal(g, f[:, ::-1])
    msg.points[2].time_from_start = msg.points[1].time_from_start
    with pytest.raises(InterfaceError, match='strictly increasing'):
        itf.unpack_controller_trajectory(msg, NAMES)
    msg = itf.pack_controller_trajectory(NAMES, 0, times, *fields)
    msg.points[3].effort = [1.0, 2.0, 3.0, 4.0]      # the reference's 2J
    with pytest.raises(InterfaceError, match='expected 2 effort'):
        itf.unpack_controller_trajectory(msg, NAMES)
    msg = itf.pack_controller_trajectory(NAMES, 0, times, *fields)
    msg.points[0].velocities[1] = float('inf')
    with pytest.raises(InterfaceError, match='non-finite'):
        itf.unpack_controller_trajectory(msg, NAMES)
    msg.points = []
    with pytest.raises(InterfaceError, match='no points'):
        itf.unpack_controller_trajectory(msg, NAMES)
