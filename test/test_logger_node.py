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

"""logger_node: e(t) against the exact r(t); files survive Ctrl-C."""

import json
import os
import subprocess

from diagnostic_msgs.msg import DiagnosticArray
from ff_snap_ros import bringup
from ff_snap_ros.nodes.logger_node import LoggerNode
from ff_snap_ros.recording import records
from ff_snap_ros.recording.reader import read_bag_info, read_messages
from ff_snap_ros.wire import layouts as itf
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosutil import Probe, spin, stop_process
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.ros
TS_NS, H_NS, N = 5_000_000, 250_000, 20
JOINTS = ['a']


def publish_period(probe, k, r, y):
    """Fine r (with r', r'') and y for period k."""
    ref = np.stack([r, np.ones_like(r), np.zeros_like(r)], axis=1)
    probe.pubs['reference_fine'].publish(itf.pack_fine(
        JOINTS, k, TS_NS, H_NS, ref[:, None], 'compact'))
    probe.pubs['output_fine'].publish(itf.pack_fine(
        JOINTS, k, TS_NS, H_NS, y[:, None], 'compact'))
    probe.pubs['joint_states'].publish(itf.pack_joint_values(
        JOINTS, k, TS_NS, [y[0]]))


def setup_probe(ctx, executor):
    probe = Probe(ctx)
    executor.add_node(probe)
    probe.publisher(Float64MultiArray, 'reference_fine')   # the default
    probe.publisher(Float64MultiArray, 'output_fine')      # layout
    probe.publisher(JointState, 'joint_states')
    return probe


def logged_periods(reports):
    """Return the periods the logger reported last on /diagnostics."""
    for msg in reversed(reports):
        for st in msg.status:
            if st.hardware_id == '/logger_node':
                return int({kv.key: kv.value for kv in st.values}['periods'])
    return None


def signal(k):
    t = k * 0.005 + np.arange(N) * 0.00025
    return np.sin(t), np.sin(t) - 1e-3 * np.cos(40 * t)


def test_in_process_records_error_and_flushes(ros, executor, tmp_path):
    ctx, _ = ros
    node = LoggerNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('output_dir', value=str(tmp_path)),
        Parameter('run_name', value='unit'),
        Parameter('npz', value=True)])
    executor.add_node(node)
    probe = setup_probe(ctx, executor)
    live = probe.listen(Float64MultiArray, 'tracking_error')
    live_rms = probe.listen(JointState, 'tracking_error_rms')
    spin(executor, lambda: probe.matched('/output_fine', subscribers=1)
         and probe.matched('/reference_fine', subscribers=1)
         and probe.matched('/tracking_error_rms', publishers=1))
    for k in range(100, 130):
        publish_period(probe, k, *signal(k))
    # A malformed message is rejected, and nothing recorded is lost.
    bad = itf.pack_fine(JOINTS, 131, TS_NS, H_NS, np.zeros((N, 1)),
                        'compact')
    bad.data.pop()
    probe.pubs['output_fine'].publish(bad)
    spin(executor, lambda: node.complete == 30 and node.rejected == 1)
    node.shutdown()
    # The live error goes out in batches of fine_batch periods, the last
    # one when the run is written.
    spin(executor, lambda: sum(itf.fine_periods(m, N) for m in live) == 30
         and live_rms and itf.stamp_ns(live_rms[-1].header.stamp) == 129
         * TS_NS)
    data = records.load_run(tmp_path / 'unit.npz')
    assert data['first_index'] == 100 and data['k'].size == 30
    r = np.concatenate([signal(k)[0] for k in range(100, 130)])
    y = np.concatenate([signal(k)[1] for k in range(100, 130)])
    np.testing.assert_array_equal(data['e_fine'][0], r - y)
    summary = json.loads((tmp_path / 'unit.json').read_text())
    assert summary['all']['rms'] == pytest.approx(
        np.sqrt(np.mean((r - y) ** 2)), rel=1e-12)
    assert os.path.getsize(tmp_path / 'unit.png') > 1000
    # The bag holds every message and the computed error.
    assert (tmp_path / 'unit' / 'metadata.yaml').exists()
    errors = [itf.unpack_fine(m, JOINTS, TS_NS, H_NS)[1][:, 0]
              for topic, m, _ in read_messages(
                  tmp_path / 'unit', topics=['/error_fine'])]
    np.testing.assert_array_equal(np.concatenate(errors), r - y)
    info = read_bag_info(tmp_path / 'unit')
    assert info['topics']['/output_fine']['count'] == 30
    assert summary['samples'] == 30 and summary['recording']['dropped'] == 0
    # The live error topics during the run: e(t) per period, running RMS.
    live_e = np.concatenate([itf.unpack_fine(m, JOINTS, TS_NS, H_NS)[1][:, 0]
                             for m in live])
    np.testing.assert_array_equal(live_e, r - y)
    assert live_rms[-1].position[0] == pytest.approx(
        summary['all']['rms'], rel=1e-12)
    assert live_rms[-1].effort[0] == pytest.approx(summary['all']['max'],
                                                   rel=1e-15)


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_a_signal_flushes_the_run(ros, executor, sub_env, tmp_path, sig):
    ctx, _ = ros
    pfile = bringup.write_params_file(
        tmp_path / 'log.yaml', 'logger_node',
        dict(joints=JOINTS, output_dir=str(tmp_path / 'runs'),
             run_name='killed', npz=True, plot=False))
    proc = subprocess.Popen([bringup.executable('logger_node'), '--ros-args',
                             '--params-file', str(pfile)], env=sub_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        probe = setup_probe(ctx, executor)
        reports = probe.listen(DiagnosticArray, '/diagnostics', qos=10)
        spin(executor, lambda: probe.matched('/output_fine', subscribers=1)
             and probe.matched('/reference_fine', subscribers=1), 30)
        for k in range(40):
            publish_period(probe, k, *signal(k))
        # The signal comes once the process has taken all 40 periods (its
        # /diagnostics say so): what is tested is the flush, not how fast
        # a loaded machine delivers.
        spin(executor, lambda: logged_periods(reports) == 40, 30)
    finally:
        code = stop_process(proc, sig=getattr(subprocess.signal, sig))
    out = proc.stdout.read().decode(errors='replace')
    assert code == 0, out
    assert 'Traceback' not in out and 'FATAL' not in out, out
    data = records.load_run(tmp_path / 'runs' / 'killed.npz')
    assert data['k'].size == 40
    summary = json.loads((tmp_path / 'runs' / 'killed.json').read_text())
    assert summary['samples'] == 40 and summary['complete']
    leftovers = [f for _, _, files in os.walk(tmp_path / 'runs')
                 for f in files if f.endswith('.tmp')]
    assert not leftovers


def test_unusable_folder_refused_at_start_and_at_run_time(ros, executor,
                                                          tmp_path):
    from ff_snap_ros.core.errors import ConfigurationError
    ctx, _ = ros
    blocker = tmp_path / 'not_a_dir'
    blocker.write_text('a file where the folder should be')
    probe = setup_probe(ctx, executor)
    with pytest.raises(ConfigurationError, match='not usable') as info:
        LoggerNode(context=ctx, parameter_overrides=[
            Parameter('joints', value=JOINTS),
            Parameter('output_dir', value=str(blocker / 'runs'))])
    # Its publishers and subscriptions were made before the folder was
    # tried.  The node destroyed them before the error went on: none is on
    # the graph, although the traceback (held in ``info``) still holds the
    # half-made node, and nothing was collected.
    assert info.traceback
    spin(executor, lambda: probe.count_publishers('/tracking_error') == 0
         and probe.count_subscribers('/output_fine') == 0
         and not any(n == 'logger_node'
                     for n, _ in probe.get_node_names_and_namespaces()),
         timeout=10.0)
    assert probe.count_publishers('/tracking_error') == 0
    assert probe.count_subscribers('/output_fine') == 0
    node = LoggerNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('output_dir', value=str(tmp_path))])
    try:
        res = node.set_parameters([Parameter('output_dir',
                                             value=str(blocker / 'x'))])
        assert not res[0].successful and 'not usable' in res[0].reason
        for bad in ('../escaped', 'a/b', '.', '', '/abs'):
            res = node.set_parameters([Parameter('run_name', value=bad)])
            assert not res[0].successful, bad
    finally:
        node.destroy_node()      # even on a failure: no writer outlives it


def test_a_new_output_dir_applies_at_once_and_stays_inside(
        ros, executor, tmp_path):
    """
    output_dir set at run time: the next ~/save writes there, not before.

    It applied only at the next ~/reset, so a ~/save right after it wrote
    to the old folder.  Now the run so far is written where it was
    recorded and a new run starts in the new folder at once.  Over rclpy's
    SetParameters and Trigger services; a folder outside the one given at
    start-up (by path, by '..' or through a link) is refused with the
    reason, and nothing is made there.
    """
    from rcl_interfaces.srv import SetParameters
    from std_srvs.srv import Trigger
    ctx, _ = ros
    root = tmp_path / 'root'
    node = LoggerNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('output_dir', value=str(root)),
        Parameter('run_name', value='run'), Parameter('plot', value=False)])
    executor.add_node(node)
    probe = setup_probe(ctx, executor)
    setter = probe.create_client(SetParameters, '/logger_node/set_parameters')
    saver = probe.create_client(Trigger, '/logger_node/save')
    spin(executor, lambda: setter.service_is_ready()
         and saver.service_is_ready()
         and probe.matched('/output_fine', subscribers=1)
         and probe.matched('/reference_fine', subscribers=1))

    def call(client, request):
        fut = client.call_async(request)
        spin(executor, fut.done, 30)
        return fut.result()

    def set_dir(path):
        return call(setter, SetParameters.Request(parameters=[
            Parameter('output_dir', value=str(path)).to_parameter_msg()]
        )).results[0]

    for k in range(10):
        publish_period(probe, k, *signal(k))
    spin(executor, lambda: node.complete == 10)
    assert set_dir(root / 'sub').successful
    saved = call(saver, Trigger.Request())
    assert saved.success and all(
        path.startswith(str(root / 'sub') + os.sep)
        for path in saved.message.split()), saved.message
    # The run before the change: written in full where it was recorded.
    spin(executor, lambda: (root / 'run.json').exists(), 30)
    assert json.loads((root / 'run.json').read_text())['samples'] == 10
    for k in range(10, 15):
        publish_period(probe, k, *signal(k))
    spin(executor, lambda: node.complete == 5)
    (tmp_path / 'elsewhere').mkdir()
    os.symlink(tmp_path / 'elsewhere', root / 'link')
    for bad in (tmp_path / 'outside', root / 'sub' / '..' / '..' / 'up',
                root / 'link' / 'x', '/'):
        res = set_dir(bad)
        assert not res.successful and 'must lie inside' in res.reason, bad
        assert node.get_parameter('output_dir').value == str(root / 'sub')
    assert not (tmp_path / 'outside').exists()
    assert not (tmp_path / 'up').exists()
    assert not (tmp_path / 'elsewhere' / 'x').exists()
    saved = call(saver, Trigger.Request())
    assert saved.success and str(root / 'sub' / 'run.json') in saved.message
    assert json.loads((root / 'sub' / 'run.json').read_text())[
        'samples'] == 5


def test_a_run_never_overwrites_another(ros, executor, tmp_path):
    ctx, _ = ros
    params = [Parameter('joints', value=JOINTS),
              Parameter('output_dir', value=str(tmp_path)),
              Parameter('run_name', value='same'),
              Parameter('samples', value=3)]
    node = LoggerNode(context=ctx, parameter_overrides=params)
    executor.add_node(node)
    probe = setup_probe(ctx, executor)
    spin(executor, lambda: probe.matched('/output_fine', subscribers=1)
         and probe.matched('/reference_fine', subscribers=1))
    for k in range(3):
        publish_period(probe, k, *signal(k))
    spin(executor, lambda: node.complete == 3 and node.writer is None)
    node.on_reset()                  # a second run with the same name
    for k in range(10, 13):
        publish_period(probe, k, *signal(k))
    spin(executor, lambda: node.complete == 3 and node.writer is None)
    node.shutdown()                  # waits for the files being written
    first = json.loads((tmp_path / 'same.json').read_text())
    second = json.loads((tmp_path / 'same-1.json').read_text())
    assert first['first_index'] == 0 and second['first_index'] == 10


def test_reference_sent_ahead_is_replaced_when_it_restarts(ros, tmp_path):
    """trajectory_node ~/reset: its grids sent ahead are taken back."""
    ctx, _ = ros
    node = LoggerNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('output_dir', value=str(tmp_path)),
        Parameter('plot', value=False)])
    try:
        epoch = 'ab' * 6

        def ref(k0, periods, offset):
            r = np.concatenate([signal(k)[0] for k in range(k0, k0 + periods)])
            x = np.stack([r + offset, np.ones_like(r), np.zeros_like(r)], 1)
            return itf.pack_fine(JOINTS, k0, TS_NS, H_NS, x[:, None], 'compact',
                                 epoch)

        def out(k):
            return itf.pack_fine(JOINTS, k, TS_NS, H_NS, signal(k)[1][:, None],
                                 'compact', epoch)
        node._on_ref_fine(ref(0, 8, 0.0))             # sent ahead: 0 .. 7
        for k in range(3):
            node._on_out_fine(out(k))
        node._on_ref_fine(ref(0, 8, 0.0))             # a replay: refused
        assert node.counters and node.complete == 3
        rejected = node.rejected
        node._on_ref_fine(ref(5, 8, 1.0))             # restarted at 5
        assert node.reference_restarts == 1 and node.rejected == rejected
        for k in range(3, 13):
            node._on_out_fine(out(k))
        assert node.complete == 13
        # Periods 5 on are paired with the new reference (offset by 1).
        assert node.summary.result()['all']['max'] > 0.5
    finally:
        node.destroy_node()      # even on a failure: no writer outlives it


def test_a_run_ending_inside_a_batch_keeps_its_own_periods(ros, tmp_path):
    """The NPZ holds the run's periods, not the rest of the last batch."""
    ctx, _ = ros
    node = LoggerNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('output_dir', value=str(tmp_path)),
        Parameter('run_name', value='short'), Parameter('samples', value=10),
        Parameter('npz', value=True), Parameter('plot', value=False)])
    try:
        r = np.concatenate([signal(k)[0] for k in range(16)])
        y = np.concatenate([signal(k)[1] for k in range(16)])
        x = np.stack([r, np.ones_like(r), np.zeros_like(r)], 1)[:, None]
        node._on_ref_fine(itf.pack_fine(JOINTS, 0, TS_NS, H_NS, x, 'compact'))
        for k0 in (0, 8):
            node._on_out_fine(itf.pack_fine(
                JOINTS, k0, TS_NS, H_NS, y[k0 * N:(k0 + 8) * N, None], 'compact'))
        assert node.complete == 10
        node.shutdown()
        data = records.load_run(tmp_path / 'short.npz')
        assert data['k'].size == 10 and data['e_fine'].shape == (1, 10 * N)
    finally:
        node.destroy_node()      # even on a failure: no writer outlives it


def test_phases_of_period_starts_are_those_of_single_points():
    """The logger's vectorised phase of each period's start (envelope)."""
    from ff_snap_ros.core import metrics
    from ff_snap_ros.nodes.logger_node import _first_point_phases
    rng = np.random.default_rng(3)
    v = rng.choice([0.0, 1e-320, 1e-12, -3.0, 5e8], 400)
    a = rng.choice([0.0, -1e-310, 2e-15, 7.0], 400)
    want = [int(metrics.classify_phases(v[i:i + 1, None],
                                        a[i:i + 1, None])[0, 0])
            for i in range(400)]
    assert _first_point_phases(v, a).tolist() == want


def _grids(k0, periods, epoch, offset=0.0):
    """reference_fine and output_fine of periods k0 .., of one epoch."""
    r = np.concatenate([signal(k)[0] for k in range(k0, k0 + periods)])
    y = np.concatenate([signal(k)[1] for k in range(k0, k0 + periods)])
    x = np.stack([r + offset, np.ones_like(r), np.zeros_like(r)], 1)
    return (itf.pack_fine(JOINTS, k0, TS_NS, H_NS, x[:, None], 'compact',
                          epoch),
            itf.pack_fine(JOINTS, k0, TS_NS, H_NS, y[:, None], 'compact',
                          epoch))


def _y(k, epoch):
    return itf.set_epoch(itf.pack_joint_values(JOINTS, k, TS_NS,
                                               [signal(k)[1][0]]), epoch)


def _logger_with_a_run(ros, tmp_path, epoch):
    """Return a logger (no plots) that has recorded periods 0..3 of ``epoch``."""
    ctx, _ = ros
    node = LoggerNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=JOINTS),
        Parameter('output_dir', value=str(tmp_path)),
        Parameter('plot', value=False)])
    try:
        ref, out = _grids(0, 4, epoch)
        node._on_value(_y(0, epoch), 'joint_states')
        node._on_ref_fine(ref)
        node._on_out_fine(out)
    except BaseException:
        node.destroy_node()
        raise
    return node


def test_the_plant_s_old_run_is_not_recorded_in_its_new_one(ros, tmp_path):
    """
    A plant reset: what still comes of the run before is refused.

    The plant's last fine grids of its old epoch can arrive after the new
    epoch's first measurement (two topics), and trajectory_node's old
    stream goes on until it follows: neither may pair with the new run.
    """
    old, new = 'a1' * 6, 'b2' * 6
    node = _logger_with_a_run(ros, tmp_path, old)
    try:
        assert node.complete == 4 and node.runs == 1
        node._on_value(_y(10, new), 'joint_states')   # the plant was reset
        assert node.runs == 2 and node.complete == 0
        rejected = node.rejected
        ref, out = _grids(10, 4, old, offset=1.0)
        node._on_out_fine(out)                        # its last grids, late
        node._on_ref_fine(ref)                        # the old reference
        assert node.rejected == rejected + 2 and not node.ref and not node.out
        ref, out = _grids(11, 4, new)
        node._on_ref_fine(ref)
        node._on_out_fine(out)
        assert node.complete == 4 and node.first == 11
        assert node.summary.result()['all']['max'] < 0.01   # nothing of +1
    finally:
        node.destroy_node()      # even on a failure: no writer outlives it


def test_a_reset_just_before_the_plant_s_new_run_is_that_run(ros, tmp_path):
    """
    ~/reset, then the plant's new epoch: one run, not a sliver and a run.

    The run the reset began holds only messages of the new epoch (here
    the reference, which came before the plant's first message): it is
    the plant's new run.
    """
    old, new = 'a1' * 6, 'b2' * 6
    node = _logger_with_a_run(ros, tmp_path, old)
    try:
        node.on_reset()
        name, runs = node.run_name, node.runs
        ref, out = _grids(10, 4, new)
        node._on_ref_fine(ref)
        node._on_value(_y(10, new), 'joint_states')
        node._on_out_fine(out)
        assert (node.run_name, node.runs) == (name, runs)
        assert node.complete == 4 and node.first == 10
        node.shutdown()
        assert json.loads((tmp_path / (name + '.json')).read_text())[
            'samples'] == 4
    finally:
        node.destroy_node()      # even on a failure: no writer outlives it
