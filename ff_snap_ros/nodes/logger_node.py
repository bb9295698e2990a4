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
logger_node: records e(t) = r(t) - y(t) on the fine grid, and the loop.

Topics (relative, remappable)
    ``reference_fine`` (in, the fine-grid layout ``fine_layout``: by
    default Float64MultiArray, ``fine_batch`` periods a message): exact r,
    r', r'' on the fine grid.
    ``output_fine`` (in, the fine-grid layout): the plant's true y(t).
    ``joint_states`` (in, JointState): y[k].
    ``feedforward_block``, ``effort_command_block`` (in, JointTrajectory,
    the effort block layout): u_ff[k] and u[k], several samples a message.
    ``tracking_error`` (out, the fine-grid layout): e(t), ``fine_batch``
    periods at a time as they are computed (``fine_layout:=trajectory
    fine_batch:=1`` for one self-describing JointTrajectory per period);
    sent only while it has a subscriber.
    ``tracking_error_rms`` (out, JointState, stamp k Ts, with each
    ``tracking_error`` message): the running RMS
    of e(t) of the run in ``position`` and the running max |e| in
    ``effort``, per joint (for ``ros2 topic echo``, rqt_plot, PlotJuggler).

Recording.  Every message is streamed, as it arrives, into a rosbag2 bag
in MCAP storage, ``<output_dir>/<run_name>/`` (``ros2 bag info``,
Foxglove, PlotJuggler), together with the computed error on
``error_fine`` (the fine-grid layout), each message at its sample time
``k Ts`` (the experiment's timeline: the simulated clock in lockstep, as
``ros2 bag record --use-sim-time`` logs, the wall clock in real time;
the publish time is when it was taken): the callbacks only
queue the messages' bytes, and a child process encodes and writes them
(:class:`ff_snap_ros.recording.writers.ProcessWriter`; ``bag_writer:=thread``:
:class:`~ff_snap_ros.recording.writers.BackgroundWriter`, a thread of this
process) and closes a chunk at least every second, so a crash loses at
most the last second (if the logger is killed, its writer process still
closes the bag); a full queue drops and counts, never blocks.  In one
process with the other nodes the writer thread took a third of the
loop's time (the interpreter lock); the child process does not.  The
summary (RMS and max of e(t), on-sample and intersample RMS, per phase)
is updated per period in O(1)
(:class:`ff_snap_ros.core.metrics.RunningSummary`), and a bounded min/max
envelope of e(t) is kept for the plot: memory is constant whatever the
run length.

Files of a run, written when ``samples`` periods are complete, on
``~/reset`` (then a new run starts, named by the current ``run_name``), on
shutdown (SIGINT, SIGTERM): the bag is closed first (``metadata.yaml``),
then ``<run_name>.npz`` if ``npz`` (converted from the bag, streaming),
``<run_name>.png`` and last ``<run_name>.json``, so the JSON's presence
means the run is complete on disk.  ``~/save`` flushes the bag and writes
the PNG and JSON of the run so far.  A run never overwrites another: if
``<run_name>`` exists, the run is ``<run_name>-1``, ``-2``, ...
``run_name`` is a plain file name, confined to ``output_dir``.  A change
of ``output_dir`` at run time takes effect at once, as a ``~/reset``
there: the run so far is written where it was recorded, and the next run
records in the new folder (so a ``~/save`` right after writes there),
which must lie inside the ``output_dir`` given at start-up (resolved,
links included): a parameter set cannot make the logger write elsewhere.

A run's sample 0 is the first period for which both r(t) and y(t) arrived
after start-up or ``~/reset``; e(t) uses only periods that have both.

The plant's runs.  A new epoch on ``joint_states`` or ``output_fine`` (the
plant restarted, or was reset by ``~/reset`` or ``~/start``) ends the run
(closed lightly: bag and JSON, ``complete: false``) and starts a new one,
unless the run holds nothing of another epoch yet (the logger was reset
just before: that run is the plant's new one).  What arrives afterwards of
the run before is refused and counted, not recorded in the new run: the
plant's last fine grids of its old epoch, and the other inputs' old
streams until their writers follow the plant to its new epoch.

Bad input is rejected before it is recorded, and counted per topic: a
layout error, a stamp off the grid or far from its stream, a value beyond
``position_limit`` (r, y), ``derivative_limit`` (r', r'') or
``max_effort`` (u_ff, u), and a repeated or older sample of a topic (a
replay would count, or overwrite, a period twice).
"""

import collections
import os
import re
import shutil
import threading

import numpy as np
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ff_snap_ros.apps import plots
from ff_snap_ros.core import metrics
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.nodes.base import FINE, LoopNode, now_ns, TIMING
from ff_snap_ros.nodes.common import DATA_QOS, result
from ff_snap_ros.nodes.parameters import Param, ParameterTable
from ff_snap_ros.recording import records
from ff_snap_ros.recording.bag import BagWriter, loop_custom_data, loop_topics
from ff_snap_ros.recording.convert import bag_to_npz
from ff_snap_ros.recording.writers import BackgroundWriter, ProcessWriter
from ff_snap_ros.wire import cdr
from ff_snap_ros.wire import layouts as itf

PARAMETERS = ParameterTable(
    TIMING, FINE,
    Param('output_dir', 'ff_snap_ros_runs', 'Folder of the run files.  A '
          'change at run time takes effect at once: the run so far is '
          'written where it was recorded and a new run starts in the new '
          'folder, which must lie inside the one given at start-up.',
          read_only=False),
    Param('run_name', 'run', 'Base name of the run files (a plain name: '
          'letters, digits, - _ .); a change names the run that starts at '
          'the next ~/reset.', read_only=False),
    Param('samples', 0, 'Write the run when this many periods are complete'
          ' (0: never by count).', low=0, high=2 ** 31 - 1),
    Param('plot', True, 'Write the PNG plot with the run.',
          read_only=False),
    Param('npz', False, 'Also write <run_name>.npz (converted from the bag '
          'when the run ends; for numpy users, costs about 0.5 ms per '
          'message).', read_only=False),
    Param('bag_writer', 'process', "Who encodes and writes the bag: "
          "'process' (a child process of the logger, so that the intake and"
          " any nodes in the same process keep the interpreter; default) or"
          " 'thread' (a thread of the logger's process)."),
    Param('pending_periods', 2000, 'Periods kept while waiting for their '
          'other half (r or y); older ones are dropped and counted.',
          low=1, high=1000000),
    Param('position_limit', 1e15, 'Largest plausible |r| and |y| [unit] '
          '(fine grids, joint_states): a message beyond it is rejected, so '
          "the run's sums stay finite.", low=0.0, high=1e18),
    Param('derivative_limit', 1e15, "Largest plausible |r'|, |r''| of "
          'reference_fine [unit/s^n]: a message beyond it is rejected.',
          low=0.0, high=1e18),
    Param('max_effort', 1e12, 'Largest plausible |u_ff| and |u| [N] '
          '(feedforward_block, effort_command_block): a message beyond '
          'it is rejected.', low=0.0, high=1e18),
)

#: After a run's last period, how long the logger waits for the values of
#: its last samples still on their way (a lossy link repairs them) [s].
CLOSE_GRACE = 1.0

#: The stamped per-sample inputs: topic, JointState field.
VALUES = (('joint_states', 'position'),)
#: The inputs of consecutive samples a message (the effort block layout).
BLOCKS = ('feedforward_block', 'effort_command_block')
_FIELD = dict(VALUES, **dict.fromkeys(BLOCKS, 'effort'))

_NAME = re.compile(r'^[A-Za-z0-9_][A-Za-z0-9_.-]*$')


def check_run_name(name):
    """Return ``name`` if it is a plain file name, else raise."""
    if not isinstance(name, str) or not _NAME.match(name) or \
            name in ('.', '..'):
        raise ConfigurationError(
            'run_name must be a plain name (letters, digits, - _ .; no '
            'path), got %r' % (name,))
    return name


def check_inside(root, path):
    """Return ``path`` if it resolves inside the folder ``root``, else raise."""
    real = os.path.realpath(path)
    if os.path.commonpath([root, real]) != root:
        raise ConfigurationError(
            'output_dir must lie inside %r, the output_dir given at start-up '
            '(a change at run time may not write elsewhere), got %r (%r)'
            % (root, path, real))
    return path


def check_folder(path):
    """Return ``path`` if it is (or can be made) a writable folder."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ConfigurationError('output_dir %r is not usable: %s'
                                 % (path, exc)) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigurationError('output_dir %r is not writable' % path)
    return path


class LoggerNode(LoopNode):
    """Continuous-time error logger; see the module docstring."""

    NAME = 'logger_node'
    PARAMETERS = PARAMETERS
    #: On SIGINT/SIGTERM, take in what is already queued first [s at most].
    DRAIN_ON_STOP = 2.0
    #: It closes the run at the stop (bag index, NPZ, JSON, plot) [s].
    STOP_LIMIT = 120.0

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        check_run_name(self.params['run_name'])
        if self.params['bag_writer'] not in ('process', 'thread'):
            raise ConfigurationError("bag_writer must be 'process' or "
                                     "'thread', got %r"
                                     % (self.params['bag_writer'],))
        self.samples = self.params['samples']
        self._j = len(self.joints)
        self.add_on_set_parameters_callback(self._on_set)
        self._subscribe_inputs()
        self.create_service(Trigger, '~/save', self._on_save)
        # The live error: e(t) of each period as it is computed (the
        # fine-grid layout) and the running RMS and max |e| of the run.
        self.pub_error = self.create_publisher(self.fine_type,
                                               'tracking_error', DATA_QOS)
        self.pub_rms = self.create_publisher(JointState,
                                             'tracking_error_rms', DATA_QOS)
        self._err = self.fine_packer_for(wire=True)     # bytes
        self.saved = []
        self._closing = []           # threads writing finished runs
        self.received = 0
        self.after_run = 0
        self.reference_restarts = 0
        self.runs = 0
        self.writer = None
        self._ref_epoch = None
        self._grace = None
        # The latest messages of each topic not of the plant's epoch: those
        # of a new plant epoch that came before its first plant message
        # belong to the new run, not the one it ends.
        self._recent = collections.defaultdict(lambda: collections.deque(
            maxlen=self.params['pending_periods']))
        # The plant's epochs that a newer one has replaced.
        self._past_plant = collections.deque(maxlen=16)
        try:
            self._start_run()
        except OSError as exc:
            raise ConfigurationError('output_dir %r is not usable: %s'
                                     % (self.params['output_dir'], exc)) \
                from None
        # What a run-time output_dir must lie in (check_inside).
        self._root = os.path.realpath(self.folder)
        self.add_post_set_parameters_callback(self._after_set)

    def _subscribe_inputs(self):
        """Subscribe to the fine grids and the per-sample values."""
        self._subs = {}
        # Its inputs come as bytes where a reader exists (the compact
        # fine grids, the per-sample values): each is read into a view
        # (ff_snap_ros.wire.cdr) and recorded in the bag as it came.
        fine_sub = self.create_raw_subscription
        self._subs['reference_fine'] = fine_sub(
            self.fine_type, 'reference_fine', self._on_ref_fine, DATA_QOS,
            'reference_fine')
        self._subs['output_fine'] = fine_sub(
            self.fine_type, 'output_fine', self._on_out_fine, DATA_QOS,
            'output_fine')
        # The per-sample values: bytes, read by their stream's known
        # layout (cdr.JointStateStream) when they have it, else decoded
        # and validated in full (_on_value).
        self._streams = {}
        for topic, _ in VALUES:
            self._streams[topic] = cdr.JointStateStream()
            self._subs[topic] = self.create_raw_subscription(
                JointState, topic,
                lambda m, topic=topic: self._on_value(m, topic), DATA_QOS,
                topic,
                fast=lambda data, topic=topic: self._on_known_value(data,
                                                                    topic))
        for topic in BLOCKS:
            self._subs[topic] = self.create_raw_subscription(
                JointTrajectory, topic,
                lambda m, topic=topic: self._on_block(m, topic), DATA_QOS,
                topic)
        # The resolved names, as the bag records them (rclpy's topic_name
        # is a call into C each time).
        self._topic_names = {topic: sub.topic_name
                             for topic, sub in self._subs.items()}

    @classmethod
    def endpoints(cls, params):
        """Publish the live error; read the fine grids and stamped values."""
        return ('tracking_error', 'tracking_error_rms'), (
            'reference_fine', 'output_fine') + tuple(
                topic for topic in _FIELD)

    def _on_set(self, params):
        for p in params:
            try:
                if p.name == 'run_name':
                    check_run_name(p.value)
                elif p.name == 'output_dir':
                    check_folder(check_inside(self._root, p.value))
            except ConfigurationError as exc:
                return result(False, str(exc))
        return result(True)

    def _after_set(self, params):
        """Record in a new output_dir at once (module docstring)."""
        for p in params:
            if p.name == 'output_dir' and \
                    os.path.abspath(p.value) != self.folder:
                self.get_logger().info('output_dir is now %s: %s' % (
                    os.path.abspath(p.value), self.on_reset()))

    # -- runs --------------------------------------------------------------

    def _start_run(self):
        """Open the bag of a new run (named by the current run_name)."""
        folder = os.path.abspath(self.get_parameter('output_dir').value)
        base = check_run_name(self.get_parameter('run_name').value)
        name, i = base, 0
        while os.path.exists(os.path.join(folder, name)) or \
                os.path.exists(os.path.join(folder, name + '.json')):
            i += 1
            name = '%s-%d' % (base, i)
        if name != base:
            self.get_logger().info('run %s exists: recording %s'
                                   % (base, name))
        self.folder, self.run_name = folder, name
        self.base = os.path.join(folder, name)
        os.makedirs(folder, exist_ok=True)
        custom = loop_custom_data(self.joints, self.ts_ns,
                                  self.substeps)
        types = loop_topics(self.fine_layout)
        self._err_topic = self.resolve_topic_name('error_fine')
        topics = [(name, types[topic], DATA_QOS)
                  for topic, name in self._topic_names.items()]
        topics.append((self._err_topic, types['error_fine'], DATA_QOS))
        if self.params['bag_writer'] == 'process':
            self.writer = ProcessWriter(self.base, topics,
                                        custom_data=custom)
        else:
            bag = BagWriter(self.base, custom_data=custom)
            for name, msg_type, qos in topics:
                bag.add_topic(name, msg_type, qos)
            self.writer = BackgroundWriter(bag)
        self.summary = metrics.RunningSummary(self.substeps)
        self._sq = np.zeros(self._j)         # live running RMS and max
        self._peak = np.zeros(self._j)
        self.envelope = metrics.Envelope(self._j)
        self.ref, self.out = {}, {}     # pending halves: k -> values
        self._last = {}                 # topic -> last sample taken
        self._run_epochs = set()        # of the messages recorded
        self.first = None
        self.last = None
        self.complete = 0
        self.unpaired = 0
        self.out_of_order = 0
        self.finished = False
        self.runs += 1

    def _close_run(self, final=True, light=False):
        """
        Write the run's files (bag, NPZ, PNG, JSON last); return the paths.

        ``final=True``: the bag is closed and the files are written on a
        thread of their own (closing the bag, converting it to NPZ and
        drawing the plot take seconds on a long run, and the intake must go
        on: a new run starts at once); the returned paths are those that
        will be written, the JSON last.  ``final=False`` (``~/save``):
        flush the bag and write the PNG and JSON of the run so far, now;
        the run goes on.  ``light=True`` (a run cut off by a plant restart,
        while the next run already streams in): only the bag and the JSON,
        whose ``complete`` is false; the NPZ and the plot, seconds of CPU
        that would starve the intake, can be made from the bag later
        (``bag_to_npz``).
        """
        if self.writer is None:
            return []
        self._emit_error(self._err.flush())
        job = dict(writer=self.writer, base=self.base, name=self.run_name,
                   last=self.last,
                   envelope=self.envelope, complete=self.complete,
                   summary=self.run_summary(final and not light),
                   final=final,
                   npz=final and not light and self.get_parameter('npz').value,
                   plot=not light and self.get_parameter('plot').value)
        if not final:
            return self._write_files(job)
        self.writer = None
        thread = threading.Thread(target=self._write_files, args=(job,),
                                  name='logger-close-%s' % self.run_name)
        thread.start()
        self._closing = [t for t in self._closing if t.is_alive()]
        self._closing.append(thread)
        return [job['writer'].bag.path, job['base'] + '.json']

    def _write_files(self, job):
        writer, base = job['writer'], job['base']
        paths = []
        try:
            if job['final']:
                writer.close()
            else:
                writer.flush(timeout=10.0)
            paths.append(writer.bag.path)
            if job['npz'] and job['complete']:
                paths.append(bag_to_npz(writer.bag.path,
                                        base + '.npz',
                                        last=job['last']))
            if job['complete'] and job['plot']:
                try:
                    t, e, ph = job['envelope'].curves()
                    paths.append(plots.errors(
                        base + '.png', t,
                        {j: e[i] for i, j in enumerate(self.joints)}, ph,
                        title='e(t): %s (min/max envelope)' % job['name']))
                except Exception as exc:   # a plot must never cost data
                    self.get_logger().error('plot failed: %s' % exc)
            summary = job['summary']
            stats = writer.stats()
            summary['recording'] = {'bag': writer.bag.path,
                                    'written': stats['written'],
                                    'dropped': stats['dropped'],
                                    'bytes': stats['bytes']}
            paths.append(records.save_json(base + '.json', summary))
        except (OSError, ValueError) as exc:
            self.get_logger().error('could not write the run %s: %s'
                                    % (base, exc))
            return []
        self.saved = paths
        self.get_logger().info('wrote %s (%d samples)'
                               % (base, job['complete']))
        return paths

    def run_summary(self, final=True):
        """Return the JSON summary of the run so far."""
        s = self.summary.result() if self.complete else {}
        s['samples'] = self.complete
        s['complete'] = bool(final)
        s['joint_names'] = list(self.joints)
        s['first_index'] = self.first
        span = 0 if self.first is None else self.last - self.first + 1
        s['gaps'] = span - self.complete
        s['unpaired'] = self.unpaired
        s['rejected'] = dict(self.counters)
        return s

    # -- intake ----------------------------------------------------------------

    def _record(self, topic, msg, epoch, k):
        """
        Record an accepted input (a message or its bytes) of ``epoch``.

        Its log time in the bag is its sample time, ``k Ts`` (k: its first
        sample), so that the bag's timeline is the experiment's: the
        simulated clock in lockstep, as ``ros2 bag record --use-sim-time``
        would log it, and the wall clock's sample instants in real time;
        its publish time is when the logger took it (the node's clock).
        """
        self.received += 1
        if self.writer is None:
            self.after_run += 1          # the run is complete: not recorded
            return
        data = _wire(msg)
        self._submit(topic, data, k)
        self._run_epochs.add(epoch)
        if epoch != self._epochs.get('plant'):
            # Only a message of another epoch than the plant's can belong
            # to a run that has not begun yet (_plant_epoch).
            self._recent[topic].append((epoch, data, k))

    def _submit(self, topic, data, k):
        """Queue a message of sample ``k`` (its log time) for the bag."""
        name = self._err_topic if topic == 'error_fine' \
            else self._topic_names[topic]
        self.writer.submit(name, data, k * self.ts_ns, now_ns(self))

    def _fits(self, topic, msg):
        """Return whether the writer of ``msg`` fits (:mod:`.peers`)."""
        return self.peer_ok(topic, self._topic_names[topic], msg)

    def _on_ref_fine(self, msg):
        if not self._fits('reference_fine', msg):
            return
        try:
            k, vals = itf.unpack_fine(msg, self.joints, self.ts_ns,
                                      self.h_ns, derivatives=3,
                                      max_periods=self.params['stamp_window'])
        except itf.InterfaceError as exc:
            self.reject('reference_fine', exc)
            return
        epoch = itf.epoch_of(msg)
        if self.of_previous_run_id('reference_fine', epoch):
            return
        if self.new_epoch_id('reference_fine', epoch):
            self.ref.clear()                  # trajectory_node restarted
        self._ref_epoch = epoch
        periods = len(vals) // self.substeps
        if not self.plausible('reference_fine', k, periods) or \
                not self.within('reference_fine', vals[:, :, 0],
                                'position_limit') or \
                not self.within('reference_fine', vals[:, :, 1:],
                                'derivative_limit'):
            return
        self._reference_restart(k, vals)
        if not self._fresh('reference_fine', k, periods):
            return
        self._record('reference_fine', msg, epoch, k)
        self._take(self.ref, k, vals)          # (N, J, 3) per period

    def _reference_restart(self, k, vals):
        """
        Take back grids trajectory_node sent ahead if its reference restarted.

        It sends a period's grid as soon as it is final, ahead of the loop;
        a ``~/reset`` of trajectory_node (same epoch) restarts the reference
        at its next sample, below what it had sent.  Periods from k on that
        are not paired yet are then replaced by the new ones (counted as
        ``reference_restarts``).  The same values again are a replay, and
        stay refused by :meth:`_fresh`.
        """
        last = self._last.get('reference_fine')
        if last is None or k > last or (self.last is not None and
                                        k <= self.last):
            return
        n = self.substeps
        old = [self.ref.get(k + i) for i in range(last - k + 1)]
        if all(o is not None and np.array_equal(o, vals[i * n:(i + 1) * n])
               for i, o in enumerate(old) if i * n < len(vals)):
            return                            # a replay: _fresh refuses it
        self.reference_restarts += 1
        self._last['reference_fine'] = k - 1
        self.warn_throttled('reference_restarts', lambda: (
            'reference_fine restarted at period %d (grids sent ahead up to %d'
            ' replaced)' % (k, last)), level='info')

    def _on_out_fine(self, msg):
        if not self._fits('output_fine', msg):
            return
        try:
            k, vals = itf.unpack_fine(msg, self.joints, self.ts_ns,
                                      self.h_ns,
                                      max_periods=self.params['stamp_window'])
        except itf.InterfaceError as exc:
            self.reject('output_fine', exc)
            return
        epoch = itf.epoch_of(msg)
        if not self._plant_epoch(epoch, 'output_fine'):
            return
        periods = len(vals) // self.substeps
        if not self.plausible('output_fine', k, periods) or \
                not self.within('output_fine', vals, 'position_limit') or \
                not self._fresh('output_fine', k, periods):
            return
        self._record('output_fine', msg, epoch, k)
        self._take(self.out, k, vals)          # (N, J) per period

    def _take(self, half, k, vals):
        """
        Store the periods k, k + 1, .. of one message; pair them.

        The periods of the message whose other half is in are taken out
        first, then the halves left waiting are bounded, then the pairs
        go to :meth:`_periods` together.
        """
        n = self.substeps
        ready = []
        for i in range(len(vals) // n):
            kk = k + i
            half[kk] = vals[i * n:(i + 1) * n]
            if self.writer is None:
                self.ref.pop(kk, None)
                self.out.pop(kk, None)
            elif kk in self.ref and kk in self.out:
                ready.append((kk, self.ref.pop(kk), self.out.pop(kk)))
        for buf in (self.ref, self.out):
            while len(buf) > self.params['pending_periods']:
                buf.pop(min(buf))
                self.unpaired += 1
        if ready:
            self._periods(ready)

    def _periods(self, ready):
        """
        Take complete periods ``[(k, ref, out), ..]``, consecutive ones at once.

        A block of consecutive periods costs what one period cost before
        (one summary update); it never reaches past the run's last period,
        so what each period counts for is as if they came one by one.
        """
        i = 0
        while i < len(ready):
            if self.writer is None:
                return                        # the run was closed
            j = i + 1
            while j < len(ready) and ready[j][0] == ready[j - 1][0] + 1:
                j += 1
            if self.samples and not self.finished:
                first = ready[i][0] if self.first is None else self.first
                j = i + min(j - i, max(1, first + self.samples - ready[i][0]))
            self._block(ready[i:j])
            i = j

    def _plant_epoch(self, epoch, topic):
        """
        Start a new run when the plant's epoch changes; False: refuse it.

        Checked on the plant's two topics, ``joint_states`` and
        ``output_fine``, whichever comes first.  The old run ends there
        (the gap is between the two runs' files) and is closed lightly;
        reference periods already tagged with the new epoch are kept.  A
        run holding nothing of another epoch is the new run already.  A
        message of an epoch the plant has left (its last fine grids of the
        old run can come after the new run's first measurement: two
        topics, no order between them) is refused.
        """
        if epoch in self._past_plant:
            self.reject(topic, "of the plant's previous run (epoch %r), "
                        'after its new run began: not recorded' % epoch)
            return False
        before = self._epochs.get('plant')
        if not self.new_epoch_id('plant', epoch):
            return True
        self._past_plant.append(before)
        for what in ('output_fine', 'joint_states'):
            self._gates.pop(what, None)
        self.plant_began_run(epoch, [t for t in self._subs
                                     if t not in ('output_fine',
                                                  'joint_states')])
        if self._run_epochs <= {epoch}:
            return True
        keep = dict(self.ref) if self._ref_epoch == epoch else {}
        if not self._discard_if_empty():
            self._close_run(light=True)
        self._start_run()
        self.ref.update(keep)
        for name, recent in self._recent.items():
            for ep, old, k in recent:
                if ep == epoch:                # recorded in the new run too
                    self._submit(name, old, k)
                    self._run_epochs.add(ep)
        return True

    def _on_known_value(self, data, topic):
        """
        Take a per-sample value's bytes (y[k], u_ff[k], u[k]) if it can.

        A message of its stream's known layout (the one before it, but for
        the stamp and the values) on the sample grid is read where its
        values lie: True.  Any other returns False, and is decoded and
        validated in full (:meth:`_on_value`), which then learns its
        layout.  Both reach the same checks.
        """
        stream = self._streams[topic]
        got = stream.read(data)
        if got is None:
            return False
        k, rest = divmod(got[0], self.ts_ns)
        if rest:
            return False
        epoch = itf.epoch_id(stream.frame_id)
        if self._value_epoch(topic, epoch):
            self._take_value(topic, epoch, k, got[1], data)
        return True

    def _on_value(self, msg, topic):
        found = self.peers.verdict(topic, self._topic_names[topic], msg)
        if any(m.refuse for m in found):
            return
        field = _FIELD[topic]
        epoch = itf.epoch_of(msg)
        if not self._value_epoch(topic, epoch):
            return
        try:
            k, vals = itf.unpack_joint_values(msg, self.joints, self.ts_ns,
                                              field)
        except itf.InterfaceError as exc:
            self.reject(topic, exc)
            return
        raw = getattr(msg, 'raw', None)
        if raw is not None and not found and list(msg.name) == self.joints:
            self._streams[topic].learn(raw, field, self._j)
        self._take_value(topic, epoch, k, vals, msg)

    def _on_block(self, msg, topic):
        """Take a block of u_ff[k] or u[k] (the effort block layout)."""
        found = self.peers.verdict(topic, self._topic_names[topic], msg)
        if any(m.refuse for m in found):
            return
        epoch = itf.epoch_of(msg)
        if not self._value_epoch(topic, epoch):
            return
        try:
            k0, vals = itf.unpack_effort_block(msg, self.joints, self.ts_ns,
                                               self.params['stamp_window'])
        except itf.InterfaceError as exc:
            self.reject(topic, exc)
            return
        self._take_value(topic, epoch, k0, vals, msg)

    def _value_epoch(self, topic, epoch):
        """Follow the epoch of a per-sample value; False: refuse it."""
        if topic == 'joint_states':
            if not self._plant_epoch(epoch, topic):
                return False
            self.plant_sample()
        elif self.of_previous_run_id(topic, epoch):
            return False
        else:
            self.new_epoch_id(topic, epoch)   # its stamps start anew
        return True

    def _take_value(self, topic, epoch, k, vals, msg):
        """
        Check valid values (finite, in order) and record them.

        ``vals``: one sample's (J,), or a block's (P, J) from sample k on.
        """
        limit = 'max_effort' if _FIELD[topic] == 'effort' \
            else 'position_limit'
        count = len(vals) if topic in BLOCKS else 1
        if not self.plausible(topic, k, count):
            return
        # The values are finite: the largest |value| decides (within()
        # says why when it is too large).
        peak = np.abs(vals).max() if topic in BLOCKS else max(map(abs, vals))
        if peak > self.params[limit] and \
                not self.within(topic, np.asarray(vals), limit):
            return
        if not self._fresh(topic, k, count):
            return
        self._record(topic, msg, epoch, k)
        if self.finished and self.writer is not None and self._values_in():
            self._end_run()                   # the last value came in

    def _fresh(self, topic, k, count=1):
        """
        Return whether samples k .. k + count - 1 are newer than the last.

        Each input is one in-order stream: a repeated or older sample is a
        replay, and recording it would count (or overwrite) a period
        twice.  It is rejected and counted instead.
        """
        last = self._last.get(topic)
        if last is not None and k <= last:
            self.reject(topic, 'repeated or old sample %d (at %d): ignored'
                        % (k, last))
            return False
        self._last[topic] = k + count - 1
        return True

    def _block(self, block):
        """
        Periods k0, k0 + 1, .. are complete: e(t), summary, bag, envelope.

        ``block`` is ``[(k, ref, out), ..]`` with consecutive k.  If the
        summary refuses the block, its periods are tried one by one, so a
        bad period costs only itself.
        """
        if self.finished:
            # After the run's last period (the rest of a batch, or periods
            # while the last values are still on their way): not the run's.
            self.after_run += len(block)
            return
        n = self.substeps
        k0 = block[0][0]
        ref = np.concatenate([r for _, r, _ in block]) if len(block) > 1 \
            else block[0][1]
        out = np.concatenate([o for _, _, o in block]) if len(block) > 1 \
            else block[0][2]
        e = (ref[:, :, 0] - out).T             # (J, N m)
        try:
            self.summary.update(e, velocity=ref[:, :, 1].T,
                                acceleration=ref[:, :, 2].T)
        except ValueError as exc:
            if len(block) > 1:
                for item in block:
                    self._block([item])
                return
            self.reject('period', exc)
            return
        m = len(block)
        k_end = k0 + m - 1
        if self.first is None:
            self.first = k0
        if self.last is not None and k0 < self.last:
            self.out_of_order += min(m, self.last - k0)
        self.last = k_end if self.last is None else max(self.last, k_end)
        self.complete += m
        self._sq += np.einsum('jn,jn->j', e, e)
        np.maximum(self._peak, np.abs(e).max(axis=1), out=self._peak)
        phases = _first_point_phases(ref[::n, 0, 1], ref[::n, 0, 2])
        span = self.ts * (1 - 1 / n)
        for p in range(m):
            self._record_error(k0 + p, e[:, p * n:(p + 1) * n])
        rel = (k0 - self.first + np.arange(m)) * self.ts
        self.envelope.add_periods(rel, rel + span,
                                  e.reshape(self._j, m, n), phases)
        # The run ends with its last period (periods lost on the way are
        # counted as gaps, and do not keep the run open forever).
        if self.samples and self.last - self.first + 1 >= self.samples \
                and not self.finished:
            self.finished = True
            if self._values_in():
                self._end_run()
            else:
                # A value of the last samples may still be in repair (a
                # lossy link): wait for it a little, not forever.
                self._grace = self.create_timer(CLOSE_GRACE, self._end_run,
                                                clock=self._steady)

    def _values_in(self):
        """Whether every per-sample value up to the last period is in."""
        return all(self._last.get(t, -1) >= self.last
                   for t in _FIELD if t in self._subs)

    def _end_run(self):
        """Close the finished run (now, or when its grace has run out)."""
        if self._grace is not None:
            self.destroy_timer(self._grace)
            self._grace = None
        if self.writer is not None:
            self._close_run()
            self.writer = None

    def _record_error(self, k, e):
        self._emit_error(self._err.add(k, e.T))

    def _emit_error(self, msgs):
        """Record and publish finished error messages, and the running RMS."""
        if not msgs or self.writer is None:
            return
        live = self.pub_error.get_subscription_count() > 0
        for msg, k in zip(msgs, self._err.firsts):
            self._submit('error_fine', msg, k)
            if live:
                self.pub_error.publish(msg)
        rms = np.sqrt(self._sq / (self.complete * self.substeps))
        self.pub_rms.publish(cdr.encode_joint_state(
            self.last * self.ts_ns, '', self.joints, rms, (), self._peak))

    def diagnostic_values(self):
        """Return the recording's figures: periods, drops, queue."""
        out = dict(periods=self.complete, unpaired=self.unpaired,
                   after_run=self.after_run, run=self.run_name,
                   reference_restarts=self.reference_restarts)
        if self.writer is not None:
            stats = self.writer.stats()
            out.update(queued=stats['queued'], dropped=stats['dropped'],
                       written=stats['written'])
        return out

    # -- services ----------------------------------------------------------

    def _on_save(self, request, response):
        if self.writer is None:
            response.success = bool(self.saved)
            response.message = ('run complete: %s' % ' '.join(self.saved)
                                if self.saved else 'nothing recorded')
            return response
        paths = self._close_run(final=False)
        response.success = bool(paths)
        response.message = (' '.join(paths) if paths else
                            'could not write the run (see the log)')
        return response

    def _discard_if_empty(self):
        """Close the run; remove its bag if nothing was recorded."""
        if self.writer is None:
            return True
        if self.writer.stats()['submitted']:
            return False
        self.writer.close()
        shutil.rmtree(self.writer.bag.path, ignore_errors=True)
        self.writer = None
        return True

    def on_reset(self):
        """Close the current run and start a new one."""
        paths = [] if self._discard_if_empty() else self._close_run()
        self._start_run()
        return 'saved %s; new run %s' % (' '.join(paths), self.run_name) \
            if paths else 'new run %s' % self.run_name

    def on_shutdown(self):
        """Write the run's files when the node stops (and wait for them)."""
        if not self._discard_if_empty():
            self._close_run()
        self.writer = None
        for thread in self._closing:
            thread.join()


def _first_point_phases(velocity, acceleration):
    """
    Phase of each period's first point, as classify_phases gives one point.

    ``velocity``, ``acceleration``: (m,), r' and r'' of joint 1 at each
    period's start.  Each point is judged against its own magnitude, as
    ``metrics.classify_phases`` does for a single point (not against the
    largest of the m).
    """
    v = np.abs(velocity)
    a = np.abs(acceleration)
    tol = metrics.PHASE_REL_TOL
    labels = np.full(v.shape, 2, dtype=np.int8)
    labels[v > tol * np.maximum(v, 1e-300)] = 1
    labels[a > tol * np.maximum(a, 1e-300)] = 0
    return labels


def _wire(msg):
    """Return what the bag records of an input: its bytes if it has them."""
    raw = getattr(msg, 'raw', None)
    return msg if raw is None else bytes(raw)


def main(args=None):
    """Run logger_node."""
    return LoggerNode.main(args)


if __name__ == '__main__':
    raise SystemExit(main())
