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

"""The streaming rosbag2 (MCAP) recorder, its reader and NPZ converter."""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

from ff_snap_ros.core import metrics
from ff_snap_ros.recording import records
from ff_snap_ros.recording.bag import (_share_dir, BagWriter, cdr_clean,
                                       loop_custom_data, LOOP_TOPICS,
                                       message_class as class_of,
                                       message_definition, type_name)
from ff_snap_ros.recording.convert import bag_to_npz, main as bag_to_npz_main
from ff_snap_ros.recording.reader import read_bag_info, read_messages, recover
from ff_snap_ros.recording.writers import (BackgroundWriter, close_run,
                                           ProcessWriter)
from ff_snap_ros.wire import layouts as itf
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
import yaml

TS_NS = 5_000_000
N = 4
H_NS = TS_NS // N
JOINTS = ['j2', 'j1']
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                 reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
TOPICS = {'/ns/' + name: t for name, t in LOOP_TOPICS.items()}


def make_run(periods=40, k0=1000, seed=0):
    """Random source arrays of a run, as the loop would produce them."""
    rng = np.random.default_rng(seed)
    j = len(JOINTS)
    ref = rng.standard_normal((periods, N, 3, j))
    ref[: periods // 4, :, 1:, :] = 0.0          # settling at the start
    ref[periods // 2:, :, 2, :] = 0.0            # constant velocity
    out = ref[:, :, 0, :] + 1e-3 * rng.standard_normal((periods, N, j))
    vals = {key: rng.standard_normal((periods, j))
            for key in ('y', 'u', 'u_ff')}
    return dict(k=np.arange(k0, k0 + periods), ref=ref, out=out, **vals)


def loop_messages(run):
    """(topic, message) of every period, in the loop's order."""
    fine = itf.FinePacker(JOINTS, TS_NS, H_NS)
    for i, k in enumerate(run['k']):
        yield '/ns/reference_fine', fine.pack(
            k, np.transpose(run['ref'][i], (0, 2, 1)))
        yield '/ns/output_fine', itf.pack_fine(JOINTS, k, TS_NS, H_NS,
                                               run['out'][i])
        e = run['ref'][i][:, 0, :] - run['out'][i]
        yield '/ns/error_fine', itf.pack_fine(JOINTS, k, TS_NS, H_NS, e)
        yield '/ns/joint_states', itf.pack_joint_values(
            JOINTS, k, TS_NS, run['y'][i])
        # u_ff as the loop sends it, in blocks; u as a bag recorded by an
        # older logger holds it, stamped per sample: both convert alike.
        yield '/ns/feedforward_block', itf.pack_effort_block(
            JOINTS, k, TS_NS, [run['u_ff'][i]])
        yield '/ns/effort_command_stamped', itf.pack_joint_values(
            JOINTS, k, TS_NS, run['u'][i], 'effort')
        yield '/ns/effort_command', itf.pack_command(run['u'][i])


def message_class(topic):
    return class_of(TOPICS[topic])


def new_bag(path, **kw):
    bag = BagWriter(path, custom_data=loop_custom_data(
        JOINTS, TS_NS, N), **kw)
    for name, t in TOPICS.items():
        bag.add_topic(name, t, QOS)
    return bag


def record(path, run, background=False, **kw):
    bag = new_bag(path, **kw)
    sent = []
    sink = BackgroundWriter(bag) if background else bag
    for topic, msg in loop_messages(run):
        t = int(run['k'][0]) * TS_NS + len(sent) * 1000
        data = serialize_message(msg)      # the packer reuses its message
        sent.append((topic, cdr_clean(data, TOPICS[topic]), t))
        (sink.submit if background else sink.write)(topic, data, t)
    sink.close()
    return bag, sent


@pytest.fixture
def run():
    return make_run()


def test_bag_reads_back_exactly_with_an_independent_decoder(tmp_path, run):
    bag, sent = record(tmp_path / 'run1', run)
    path = tmp_path / 'run1' / 'run1_0.mcap'
    files = sorted(os.listdir(tmp_path / 'run1'))
    assert files == ['metadata.yaml', 'run1_0.mcap']
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        got = list(reader.iter_decoded_messages(log_time_order=False))
        assert summary.statistics.message_count == len(sent)
    assert len(got) == len(sent)
    for (schema, channel, message, decoded), (topic, data, t) in zip(
            got, sent):
        assert channel.topic == topic and message.data == data
        assert message.log_time == t
        assert schema.name == TOPICS[topic]
        assert schema.encoding == 'ros2msg'
        assert channel.message_encoding == 'cdr'
    # Values decoded by mcap-ros2-support from the bag's own schema text.
    fine = [d for s, c, m, d in got if c.topic == '/ns/reference_fine']
    for i, msg in enumerate(fine):
        assert msg.joint_names == JOINTS
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec \
            == run['k'][i] * TS_NS
        for p, pt in enumerate(msg.points):
            assert list(pt.positions) == run['ref'][i, p, 0].tolist()
            assert list(pt.accelerations) == run['ref'][i, p, 2].tolist()
    cmd = [d for s, c, m, d in got if c.topic == '/ns/effort_command']
    assert [list(c.data) for c in cmd] == run['u'].tolist()
    # And by rclpy through read_messages.
    msgs = list(read_messages(tmp_path / 'run1',
                              topics=['/ns/joint_states']))
    assert [list(m.position) for _, m, _ in msgs] == run['y'].tolist()
    assert all(isinstance(m, JointState) for _, m, _ in msgs)


def test_schema_and_channel_metadata_as_rosbag2_writes_them(tmp_path, run):
    record(tmp_path / 'b', run)
    with open(tmp_path / 'b' / 'b_0.mcap', 'rb') as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: s.data.decode() for s in summary.schemas.values()}
    text = schemas['trajectory_msgs/msg/JointTrajectory']
    sep = '\n' + '=' * 80 + '\nMSG: '
    parts = text.split(sep)
    assert [p.split('\n', 1)[0] for p in parts[1:]] == [
        'std_msgs/Header', 'builtin_interfaces/Time',
        'trajectory_msgs/JointTrajectoryPoint', 'builtin_interfaces/Duration']
    assert 'JointTrajectoryPoint[] points' in parts[0]
    assert schemas['std_msgs/msg/Float64MultiArray'].count(sep) == 2
    for ch in summary.channels.values():
        qos = yaml.safe_load(ch.metadata['offered_qos_profiles'])
        assert qos[0]['history'] == 'keep_last' and qos[0]['depth'] == 200
        assert qos[0]['reliability'] == 'reliable'
        assert qos[0]['durability'] == 'transient_local'
        assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
    assert summary.chunk_indexes


def test_metadata_yaml(tmp_path, run):
    bag, sent = record(tmp_path / 'm', run)
    with open(tmp_path / 'm' / 'metadata.yaml') as f:
        meta = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['m_0.mcap']
    times = [t for _, _, t in sent]
    assert meta['message_count'] == len(sent)
    assert meta['starting_time'] == {'nanoseconds_since_epoch': min(times)}
    assert meta['duration'] == {'nanoseconds': max(times) - min(times)}
    assert meta['files'] == [{
        'path': 'm_0.mcap',
        'starting_time': {'nanoseconds_since_epoch': min(times)},
        'duration': {'nanoseconds': max(times) - min(times)},
        'message_count': len(sent)}]
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {name: sum(1 for s in sent if s[0] == name)
                      for name in TOPICS}
    tm = meta['topics_with_message_count'][0]['topic_metadata']
    assert set(tm) == {'name', 'type', 'serialization_format',
                       'offered_qos_profiles', 'type_description_hash'}
    assert tm['serialization_format'] == 'cdr'
    assert tm['offered_qos_profiles'][0]['deadline'] == {'sec': 0,
                                                         'nsec': 0}
    assert meta['compression_format'] == '' and meta['ros_distro'] == 'jazzy'
    assert meta['custom_data']['ff_snap_ros.ts_ns'] == str(TS_NS)
    # The in-file copy (rosbag2's MCAP plugin reads it) says the same.
    info = read_bag_info(tmp_path / 'm')
    assert not info['truncated'] and info['message_count'] == len(sent)


def test_truncated_file_keeps_every_complete_chunk(tmp_path, run):
    # A crash: the file is cut anywhere; every chunk before the cut reads.
    bag = new_bag(tmp_path / 'c', chunk_bytes=2000)
    sent = []
    ends = []                                   # file size after a chunk
    for topic, msg in loop_messages(run):
        data = cdr_clean(serialize_message(msg), TOPICS[topic])
        bag.write(topic, data, len(sent))
        sent.append(data)
        if bag.buffered_bytes == len(data):     # a chunk was just closed
            ends.append((bag.file_bytes, len(sent) - 1))
    bag.flush()
    ends.append((bag.file_bytes, len(sent)))
    assert len(ends) > 5
    full = open(tmp_path / 'c' / 'c_0.mcap', 'rb').read()  # never closed
    for size, kept in ends[1:-1]:
        for cut in (size, size + 5, size + 300):
            part = tmp_path / ('cut%d' % cut)
            part.mkdir()
            (part / 'cut_0.mcap').write_bytes(full[:cut])
            got = [d for _, d, _ in read_messages(part, raw=True)]
            assert got == sent[:len(got)]
            assert len(got) >= kept
            info = read_bag_info(part)
            assert info['truncated']
            assert info['custom_data']['ff_snap_ros.substeps'] == str(N)
            shutil.rmtree(part)
    # recover() turns the cut file into a complete bag.
    part = tmp_path / 'rec'
    part.mkdir()
    size, kept = ends[3]
    (part / 'rec_0.mcap').write_bytes(full[:size + 7])
    assert recover(part) == kept
    with open(part / 'rec_0.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == kept
        assert [m.data for _, _, m in reader.iter_messages(
            log_time_order=False)] == sent[:kept]
    assert yaml.safe_load((part / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['message_count'] == kept


def test_chunks_close_by_size_and_by_time(tmp_path):
    bag = BagWriter(tmp_path / 't', chunk_bytes=10**9,
                    chunk_span_ns=10**9)
    bag.add_topic('/x', Float64MultiArray)
    msg = Float64MultiArray(data=[1.0])
    for i in range(1000):                       # 200 Hz for 5 s
        bag.write('/x', msg, i * 5_000_000)
    bag.close()
    with open(tmp_path / 't' / 't_0.mcap', 'rb') as f:
        idx = make_reader(f).get_summary().chunk_indexes
    assert len(idx) == 5
    assert all(c.message_end_time - c.message_start_time < 10**9
               for c in idx)


@pytest.mark.slow
def test_buffered_memory_is_bounded(tmp_path):
    # 200 000 messages; what the writer holds never exceeds one chunk.
    bag = BagWriter(tmp_path / 'big', chunk_bytes=64 << 10)
    bag.add_topic('/js', JointState)
    data = cdr_clean(serialize_message(itf.pack_joint_values(
        ['a'] * 6, 0, 1, np.ones(6))), JointState)
    peak = 0
    for i in range(200_000):
        bag.write('/js', data, i * 1000)
        peak = max(peak, bag.buffered_bytes)
    bag.close()
    assert peak <= (64 << 10) + len(data)
    assert bag.chunks >= 200_000 * len(data) // (64 << 10)
    assert read_bag_info(tmp_path / 'big')['message_count'] == 200_000


def test_background_writer(tmp_path, run):
    bag, sent = record(tmp_path / 'bg', run, background=True)
    got = list(read_messages(tmp_path / 'bg', raw=True))
    assert got == sent


def test_background_overflow_is_counted(tmp_path):
    bag = BagWriter(tmp_path / 'o')
    bag.add_topic('/x', Float64MultiArray)
    w = BackgroundWriter(bag, max_queue=10)
    with w._cond:                     # hold the writer thread off
        ok = [w.submit('/x', b'\0\1\0\0' + bytes(8), i) for i in range(15)]
    assert ok == [True] * 10 + [False] * 5
    w.flush()
    st = w.stats()
    assert st['dropped'] == 5 and st['written'] == 10 and st['queued'] == 0
    assert st['submitted'] == 15 and st['flushes'] >= 1
    w.close()
    assert w.stats()['bytes'] == os.path.getsize(tmp_path / 'o' / 'o_0.mcap')
    with pytest.raises(KeyError):
        w.submit('/unknown', b'', 0)


def test_background_flush_writes_a_readable_prefix(tmp_path, run):
    bag = new_bag(tmp_path / 'f')
    w = BackgroundWriter(bag)
    msgs = list(loop_messages(run))[:20]
    msgs = [(t, deserialize_message(serialize_message(m), message_class(t)))
            for t, m in msgs]           # copies: the packer reuses one
    for i, (topic, msg) in enumerate(msgs):
        w.submit(topic, msg, i)
    assert w.flush(timeout=30)
    got = list(read_messages(tmp_path / 'f', raw=True))   # still open
    assert [d for _, d, _ in got] == [
        cdr_clean(serialize_message(m), TOPICS[t]) for t, m in msgs]
    w.close()


def test_bag_to_npz_equals_the_source_arrays(tmp_path, run):
    # Out of order and duplicated periods, a missing y and a gap, as the
    # logger may receive them.
    bag, _ = record(tmp_path / 'n', run)
    npz = bag_to_npz(tmp_path / 'n')
    assert npz == str(tmp_path / 'n') + '.npz'
    got = records.load_run(npz)
    k = run['k']
    j, kk = len(JOINTS), k.size

    def fine(a):                        # (K, N, J) -> (J, K N)
        return np.transpose(a, (2, 0, 1)).reshape(j, -1)

    r = fine(run['ref'][:, :, 0])
    v = fine(run['ref'][:, :, 1])
    a = fine(run['ref'][:, :, 2])
    y = fine(run['out'])
    want = dict(joints=np.array(JOINTS), ts=TS_NS / 1e9, substeps=N,
                first_index=k[0], k=k - k[0], t=(k - k[0]) * (TS_NS / 1e9),
                r_fine=r, v_fine=v, a_fine=a, y_fine=y, e_fine=r - y,
                phase=metrics.classify_phases(v, a),
                y=run['y'].T, u=run['u'].T, u_ff=run['u_ff'].T)
    want['t_fine'] = ((k - k[0])[:, None] * (TS_NS / 1e9) + np.arange(N)[
        None, :] * (TS_NS / 1e9 / N)).reshape(-1)
    assert sorted(got) == sorted(want)
    for key, val in want.items():
        np.testing.assert_array_equal(got[key], val, err_msg=key)
        assert got[key].dtype == np.asarray(val).dtype, key
    assert got['e_fine'].shape == (j, kk * N)
    assert set(np.unique(got['phase'])) == {0, 1, 2}


def test_bag_to_npz_like_the_logger_with_gaps(tmp_path, run):
    bag = new_bag(tmp_path / 'g')
    msgs = [(t, serialize_message(m)) for t, m in loop_messages(run)]
    per = len(msgs) // run['k'].size
    t = 0
    for i, (topic, msg) in enumerate(msgs):
        period = i // per
        if period == 5 and topic.endswith('output_fine'):
            continue                     # period 5 incomplete: dropped
        if period == 7 and topic.endswith('joint_states'):
            continue                     # y missing: nan
        bag.write(topic, msg, t)
        t += 1
    bag.close()
    got = records.load_run(bag_to_npz(tmp_path / 'g',
                                      tmp_path / 'out.npz'))
    k = run['k'] - run['k'][0]
    np.testing.assert_array_equal(got['k'], np.delete(k, 5))
    assert np.isnan(got['y'][:, 6]).all()          # period 7 (index 6)
    assert not np.isnan(got['y'][:, 5]).any()


def test_main_converts(tmp_path, run, capsys):
    record(tmp_path / 'cli', run)
    assert bag_to_npz_main([str(tmp_path / 'cli'), '-o',
                            str(tmp_path / 'x.npz')]) == 0
    assert os.path.exists(tmp_path / 'x.npz')


def test_close_run_writes_the_summary_after_the_bag(tmp_path, run):
    bag = new_bag(tmp_path / 's')
    w = BackgroundWriter(bag)
    for i, (topic, msg) in enumerate(loop_messages(run)):
        w.submit(topic, msg, i)
    path = close_run(w, tmp_path / 's.json', {'rms': 1.0})
    assert bag.closed and os.path.exists(tmp_path / 's' / 'metadata.yaml')
    assert os.path.getmtime(path) >= os.path.getmtime(
        tmp_path / 's' / 'metadata.yaml')
    import json
    s = json.loads(open(path).read())
    assert s['rms'] == 1.0 and s['recording']['dropped'] == 0
    assert s['recording']['messages']['/ns/joint_states'] == run['k'].size


def test_refuses_a_used_folder(tmp_path):
    (tmp_path / 'u').mkdir()
    (tmp_path / 'u' / 'x').write_text('')
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / 'u')


def test_message_definition_format():
    text = message_definition(JointTrajectory)
    assert text.startswith(open(os.path.join(
        _share_dir('trajectory_msgs'), 'msg',
        'JointTrajectory.msg')).read())
    assert type_name('sensor_msgs/JointState') == \
        'sensor_msgs/msg/JointState'
    assert class_of('std_msgs/msg/Float64MultiArray') is \
        Float64MultiArray


def kill_while_recording(path, open_writer):
    """
    SIGKILL a process that records; return the values it wrote.

    ``open_writer``: the lines that make ``w`` (a writer of topic ``/x``)
    at ``sys.argv[1]``.  The process writes 500 messages, flushes, then
    goes on writing until it is killed 0.3 s later.
    """
    script = textwrap.dedent("""
        import sys, time
        from ff_snap_ros.recording.bag import BagWriter
        from ff_snap_ros.recording.writers import (BackgroundWriter,
                                                   ProcessWriter)
        from std_msgs.msg import Float64MultiArray
    """) + textwrap.dedent(open_writer) + textwrap.dedent("""
        for i in range(500):
            w.submit('/x', Float64MultiArray(data=[float(i)]), i)
        w.flush()
        print('flushed', flush=True)
        i = 500
        while True:
            w.submit('/x', Float64MultiArray(data=[float(i)]), i)
            i += 1
            time.sleep(0.001)
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [os.path.dirname(os.path.dirname(os.path.abspath(__file__)))]
        + sys.path))
    proc = subprocess.Popen([sys.executable, '-c', script, str(path)],
                            stdout=subprocess.PIPE, env=env, text=True)
    try:
        assert proc.stdout.readline().strip() == 'flushed'
        proc.stdout.close()
        time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()


def test_killed_writer_loses_only_the_open_chunk(tmp_path):
    # A real crash: SIGKILL while the writer thread is mid-run.
    kill_while_recording(tmp_path / 'k', """
        bag = BagWriter(sys.argv[1])
        bag.add_topic('/x', Float64MultiArray)
        w = BackgroundWriter(bag, flush_period=0.05)
    """)
    got = [m.data[0] for _, m, _ in read_messages(tmp_path / 'k')]
    assert len(got) >= 500
    assert got == [float(i) for i in range(len(got))]
    assert not os.path.exists(tmp_path / 'k' / 'metadata.yaml')
    assert recover(tmp_path / 'k') == len(got)


def test_cdr_clean_cuts_rclpys_stray_bytes(run):
    # rclpy (rmw_fastrtps) returns the estimated size: stray bytes after
    # the message and in the padding.  The exact sizes below are those of
    # an independent CDR implementation (rosbags 0.11.9) for these
    # messages (J = 2, N = 4).
    msgs = dict(loop_messages(make_run(periods=1)))
    for topic, size in (('/ns/joint_states', 68),
                        ('/ns/reference_fine', 368),
                        ('/ns/output_fine', 208)):
        msg = msgs[topic]
        raw = serialize_message(msg)
        clean = cdr_clean(raw, TOPICS[topic])
        assert len(clean) == size <= len(raw)
        assert cdr_clean(clean, TOPICS[topic]) == clean
        assert cdr_clean(serialize_message(msg), TOPICS[topic]) == clean
        back = deserialize_message(clean, message_class(topic))
        assert serialize_message(back)[:4] == clean[:4]
        assert cdr_clean(serialize_message(back), TOPICS[topic]) == clean
    # What it cannot walk is left alone.
    assert cdr_clean(b'\x00\x00\x00\x00abc', JointState) == \
        b'\x00\x00\x00\x00abc'
    assert cdr_clean(b'\x00\x01\x00\x00', JointState) == \
        b'\x00\x01\x00\x00'


def test_process_writer_writes_what_the_thread_writer_writes(tmp_path, run):
    """Write with the logger's default writer: the same bag, counted."""
    _, sent = record(tmp_path / 'bg', run, background=True)
    topics = [(n, t, QOS) for n, t in TOPICS.items()]
    w = ProcessWriter(tmp_path / 'pw', topics,
                      custom_data=loop_custom_data(JOINTS, TS_NS, N))
    for topic, data, t in sent:
        assert w.submit(topic, data, t)
    assert w.flush(timeout=30)
    assert w.stats()['written'] == len(sent)
    w.close(timeout=30)
    assert list(read_messages(tmp_path / 'pw', raw=True)) == sent
    a, b = (read_bag_info(tmp_path / x) for x in ('pw', 'bg'))
    assert a['topics'] == b['topics'] and \
        a['message_count'] == b['message_count'] == len(sent)
    st = w.stats()
    assert (st['submitted'], st['written'], st['dropped']) == \
        (len(sent), len(sent), 0)
    assert sum(t['count'] for t in w.bag.topics.values()) == len(sent)
    assert st['bytes'] == os.path.getsize(tmp_path / 'pw' / 'pw_0.mcap')
    assert not w.submit(sent[0][0], sent[0][1], 0)      # closed: counted
    assert w.stats()['dropped'] == 1
    with pytest.raises(KeyError):
        w.submit('/unknown', b'', 0)
    with pytest.raises(OSError, match='exists'):
        ProcessWriter(tmp_path / 'pw', [('/x', Float64MultiArray, [])])


def test_process_writer_closes_the_bag_when_its_owner_is_killed(tmp_path):
    # SIGKILL of the process that records: its writer process sees the
    # pipe close and finishes the bag (metadata.yaml and all).
    kill_while_recording(tmp_path / 'k', """
        w = ProcessWriter(sys.argv[1], [('/x', Float64MultiArray, [])])
    """)
    meta = tmp_path / 'k' / 'metadata.yaml'
    end = time.monotonic() + 30
    while not meta.exists() and time.monotonic() < end:
        time.sleep(0.05)
    assert meta.exists()
    got = [m.data[0] for _, m, _ in read_messages(tmp_path / 'k')]
    assert len(got) >= 500
    assert got == [float(i) for i in range(len(got))]
    info = read_bag_info(tmp_path / 'k')
    assert info['message_count'] == len(got)
