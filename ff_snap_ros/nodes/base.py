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
The base of the loop's nodes: what every node of the loop shares.

:class:`LoopNode` owns the contract the five nodes have in common:

* parameters declared from the node's one table (``PARAMETERS``, see
  :mod:`.parameters`), the shared timing (``joints``, ``ts`` and, for
  fine-grid nodes, ``substeps``) checked once;
* per-reason counters of rejected input (:meth:`LoopNode.reject`: counted,
  logged throttled, never raised);
* the writer's timing in every loop message's ``frame_id``
  (:meth:`LoopNode.frame`), and the check of what each input's writer
  says of its own (:mod:`.peers`: another mode, ts, joints or actuation
  delay is reported once, counted and refused);
* the ``~/reset`` service (calls :meth:`LoopNode.on_reset`) and the
  ``~/matched`` service (matched peers per endpoint, JSON);
* the topics it reads and writes (:meth:`LoopNode.endpoints`), from which
  bringup derives the expected graph;
* deadline accounting (``deadlines``, a
  :class:`ff_snap_ros.core.deadlines.DeadlineMonitor`) and its report on
  ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) once a second,
  with the node's counters; a one-line summary at shutdown;
* periodic work phase-locked to the ``k Ts`` grid of the ROS clock
  (:class:`PhaseLockedTimer`);
* ``main()``: the Jazzy idiom (:func:`.common.run`).
"""

import collections
import functools
import json
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ff_snap_ros.wire import cdr
from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import paper
from ff_snap_ros.core.deadlines import DeadlineMonitor
from ff_snap_ros.core.errors import ConfigurationError, InterfaceError
from ff_snap_ros.core.experiment import realtime_delay
from ff_snap_ros.core.stamps import StampGate
from ff_snap_ros.nodes import scheduling
from ff_snap_ros.nodes.common import matched_endpoints, run
from ff_snap_ros.nodes.parameters import Param
from ff_snap_ros.nodes.peers import PeerCheck

__all__ = ['DIAGNOSTICS_PERIOD', 'FINE', 'LockstepWait', 'LoopNode',
           'PhaseLockedTimer', 'TIMING', 'WAIT_LIMIT']

#: Period of the /diagnostics report [s, steady clock].
DIAGNOSTICS_PERIOD = 1.0

#: A node on sim time that has had no /clock this long says so [s, steady].
SIM_CLOCK_WAIT = 5.0

#: Parameters every node of the loop has.
TIMING = (
    Param('joints', ['joint1'], 'Joint names, in order.'),
    Param('ts', paper.TS, 'Control period [s].', low=1e-6, high=10.0),
    Param('stamp_window', 200, 'Plausible stamps: a message more than this '
          'many samples from its stream is refused and counted (3 '
          'consecutive agreeing messages move the stream); also the most '
          'samples one message may carry [samples].', low=1,
          high=1000000),
) + scheduling.SCHEDULING


def _default_delay(values):
    """Real time (plant mode, trajectory timer sync): D; lockstep: 0."""
    realtime = values.get('mode', values.get('sync')) in ('realtime', 'timer')
    return realtime_delay(values['ts']) if realtime else 0.0


#: The actuation delay D, for the plant (when its input acts) and for
#: trajectory_node (the grid its actuation_reference is on): one default,
#: declared after ``mode`` (plant) or ``sync`` (trajectory_node).
ACTUATION_DELAY = Param(
    'actuation_delay', _default_delay, 'D [s]: command u[k] acts on '
    '[k Ts + D, (k+1) Ts + D).  The plant applies it so; trajectory_node '
    'starts every move and goal D after its sample and publishes '
    'actuation_reference, r(k Ts + D), for the feedforward.  Plant and '
    'trajectory_node must agree (docs/actuation.md).', kind=float, low=0.0,
    high=10.0, default_text='%d period(s), ts, in real time (mode:=realtime, '
    'sync:=timer), 0 in lockstep' % paper.ACTUATION_DELAY_PERIODS)

#: Lockstep: how long a node waits for a missing input before it fails
#: loudly (plant_simulator_node for u[k], feedback_node for r[k], u_ff[k]).
WAIT_LIMIT = Param(
    'lockstep_wait_limit', 60.0, 'Lockstep: an input of sample k still '
    'missing this long [s, wall] after its wait began is given up on: an '
    'ERROR, counted (wait_failures on /diagnostics, whose report then says '
    'the run is incomplete), and the node goes on as in real time.  Until '
    'then it waits, whatever the wall clock says, so that the result never '
    'depends on how long an input took; after input_timeout the wait is '
    'warned (throttled) and on /diagnostics (lockstep_waiting.<input>: the '
    'sample, lockstep_waiting_s.<input>: how long) [s, 0: wait for ever].',
    low=0.0, high=1e6)

#: The fine grid, for the nodes that publish or record it.
FINE = (
    Param('substeps', paper.SUBSTEPS, 'Fine-grid points per period.',
          low=1, high=10000),
    Param('fine_layout', 'compact', "Fine-grid message layout: 'compact' "
          "(std_msgs/Float64MultiArray, one buffer) or 'trajectory' "
          '(trajectory_msgs/JointTrajectory, self-describing); writer and '
          'readers must agree (docs/interfaces.md).'),
    Param('fine_batch', paper.FINE_BATCH, 'Whole periods per fine-grid '
          'message (at most stamp_window, which readers allow per '
          'message); the logger sees a period up to this many periods '
          'later [periods].', low=1, high=1000),
)


def now_ns(node):
    """
    Return ``node``'s ROS clock time [ns] (sim time when it uses it).

    ``get_clock().now().nanoseconds`` without the ``Time`` object it builds
    and drops: 1.6 against 4.3 us here, and the loop reads the clock a few
    times per sample.
    """
    handle = node.get_clock().handle
    with handle:
        return handle.get_now().nanoseconds


class LoopNode(Node):
    """
    A node of the loop; subclasses set ``NAME`` and ``PARAMETERS``.

    After ``__init__`` the node has ``params`` (every parameter's value),
    ``joints`` (names), ``ts`` [s], ``ts_ns`` and, with a fine grid,
    ``substeps`` and ``h_ns``; ``counters`` counts rejections per reason.
    """

    NAME = None
    PARAMETERS = None

    def __init_subclass__(cls, **kwargs):
        """
        Make a node that fails to build destroy what it has made.

        A constructor that raises half-way (a bad parameter, an unusable
        output_dir) has already made publishers, services and a timer; left
        to the garbage collector they stay on the graph, and a transient-
        local writer among them serves its history to new readers.  A
        script that builds nodes in its own process (bringup, tests) would
        then match endpoints of a node that does not exist.  So the
        outermost constructor destroys the node before the error goes on.
        """
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get('__init__')
        if init is None:
            return

        @functools.wraps(init)
        def guarded(self, *args, **kw):
            depth = self.__dict__.get('_init_depth', 0)
            self._init_depth = depth + 1
            try:
                init(self, *args, **kw)
            except BaseException:
                if depth == 0 and self.__dict__.get('_built_node'):
                    self.destroy_node()
                raise
            finally:
                self._init_depth = depth
        cls.__init__ = guarded

    def __init__(self, **kwargs):
        super().__init__(self.NAME, **kwargs)
        self._built_node = True      # rclpy's Node exists: destroyable
        self.params = self.PARAMETERS.declare(self)
        self.joints = list(self.params['joints'])
        self.ts = self.params['ts']
        if not self.joints or len(set(self.joints)) != len(self.joints):
            raise ConfigurationError(
                'joints must be unique, non-empty names, got %s'
                % self.joints)
        try:
            self.ts_ns = itf.period_ns(self.ts)
            if 'substeps' in self.params:
                self._fine_grid()
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        self.counters = collections.Counter()
        self._warned = {}            # what -> last warning [s, monotonic]
        self.scheduling, refused = scheduling.apply(
            scheduling.priority_for(
                self.NAME, self.params['thread_priority'],
                self.in_real_time() and not self.on_sim_time),
            self.params['lock_memory'])
        for text in refused:
            self.get_logger().warn(text)
        scheduling.GC_WATCH.install()
        self._gates = {}
        # This process's epoch id (restart detection downstream) and the
        # epoch last seen on each input stream.
        self.session = itf.fresh_epoch()
        self._epochs = {}
        self.epoch_changes = collections.Counter()
        # Inputs still of the plant's previous run: input -> [its epoch,
        # plant samples left before it is taken as not following].
        self._previous_run = {}
        self.deadlines = DeadlineMonitor(self.ts)
        #: The node's :class:`LockstepWait` s (their failures mark the run).
        self.lockstep_waits = []
        self.peers = PeerCheck(self, self.peer_rules)
        self._frame_tail = itf.loop_frame('', self.timing())
        self.create_service(Trigger, '~/reset', self._on_reset_service)
        self.create_service(Trigger, '~/matched', self._on_matched_service)
        self._pub_diag = self.create_publisher(DiagnosticArray,
                                               '/diagnostics',
                                               QoSProfile(depth=10))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics,
                          clock=self._steady)
        self._shut = False
        if self.on_sim_time:
            self._clock_watch = self.create_timer(
                SIM_CLOCK_WAIT, self._check_sim_clock, clock=self._steady)

    def _fine_grid(self):
        """Check and keep the fine grid's parameters (or raise ValueError)."""
        self.substeps = self.params['substeps']
        self.h_ns = itf.period_ns(self.ts / self.substeps, 'ts/substeps')
        if self.h_ns * self.substeps != self.ts_ns:
            raise ValueError('ts must be a whole number of substeps ns')
        self.fine_layout = itf.fine_layout(self.params['fine_layout'])
        if self.params['fine_batch'] > self.params['stamp_window']:
            raise ValueError(
                'fine_batch (%d) must not exceed stamp_window (%d): a reader '
                'refuses a message of more periods'
                % (self.params['fine_batch'], self.params['stamp_window']))
        self.fine_type = itf.FINE_TYPES[self.fine_layout]

    # -- the shared contract ---------------------------------------------------

    @classmethod
    def endpoints(cls, params):
        """
        Return the relative topics the node writes and reads.

        ``params`` are its parameter values (defaults filled in).
        Returns ``(publishes, subscribes)``, two tuples of topic names.
        """
        raise NotImplementedError

    def in_real_time(self):
        """Return whether the node runs its loop on the wall clock."""
        return False

    def in_lockstep(self):
        """
        Return whether the loop runs in lockstep: no wall clock in a value.

        A node on sim time (``/clock``, the lockstep plant's), or one whose
        own parameters say it does not run on the wall clock.
        """
        return self.on_sim_time or not self.in_real_time()

    def timing(self):
        """Return what this node's messages say of its ts (and more)."""
        return {'ts': self.ts_ns}

    def frame(self, epoch):
        """Return the ``frame_id`` of a message of ``epoch``: + timing."""
        return epoch + self._frame_tail

    def peer_rules(self, what, timing):
        """
        Return this node's own mismatches with a writer's ``timing``.

        Beyond ts and joints (:func:`.peers.mismatches`): a list of
        :class:`.peers.Mismatch`; none by default.
        """
        return []

    def peer_ok(self, what, topic, msg):
        """Return whether input ``what``'s writer fits (:mod:`.peers`)."""
        return self.peers.accept(what, topic, msg)

    @property
    def on_sim_time(self):
        """Return whether the node's ROS clock is sim time (/clock)."""
        return bool(self.get_parameter('use_sim_time').value)

    @property
    def rejected(self):
        """Return the number of rejected inputs, all reasons together."""
        return sum(self.counters.values())

    def reject(self, what, reason):
        """
        Refuse one bad input: count it under ``what`` and say why.

        The warning is throttled to once a second per input, so a stream
        of bad messages cannot flood the log; the node keeps its last
        valid data.  The throttle is checked here, before the logger is
        called: rclpy's own throttle first looks up the caller's source
        line (about 0.5 ms a call), which made a flood of 10 000 bad
        messages cost the node's executor seconds.
        """
        self.counters[what] += 1
        self.warn_throttled(what, '%s rejected: %s' % (what, reason))

    def warn_throttled(self, key, text, level='warn'):
        """
        Log ``text`` at most once a second per ``key`` (cheaply).

        Every throttled message of the nodes goes through here, not
        through rclpy's ``throttle_duration_sec``: that one looks up the
        caller's source line (``inspect``, a ``stat`` of the file) on
        every call, also the ones it then drops.  A node that warns per
        sample when overloaded paid that for every sample (15 % of
        feedback_node's profile in a loaded real-time run), which made
        the overload worse.  ``text`` may be a callable, formatted only
        when it is logged.
        """
        if level not in ('info', 'warn', 'error'):
            raise ValueError('level: info, warn or error, got %r' % (level,))
        now = time.monotonic()
        last = self._warned.get(key)
        if last is not None and now - last < 1.0:
            return
        self._warned[key] = now
        text = text() if callable(text) else text
        # One call site per severity: rclpy refuses a call site whose
        # severity changes between calls.
        if level == 'info':
            self.get_logger().info(text)
        elif level == 'error':
            self.get_logger().error(text)
        else:
            self.get_logger().warn(text)

    def create_raw_subscription(self, msg_type, topic, callback, qos, what,
                                fast=None):
        """
        Subscribe to ``topic`` taking bytes: ``callback(view)``.

        For the loop's per-sample inputs: rclpy hands over the CDR bytes
        (a raw subscription) and :mod:`ff_snap_ros.wire.cdr` reads them into a
        view with the message's attributes (and ``view.raw``, the bytes,
        which the logger records as they are), so no Python message is
        built.  Bytes that are not a well-formed message are rejected
        under ``what`` like any other bad input.  The topic's type on the
        graph is ``msg_type`` as before: writers and tools see no change.
        A type without a reader there is subscribed as messages.

        ``fast(data)``, if given, sees the bytes first and returns True when
        it has dealt with them (a reader that knows its stream's layout);
        otherwise they are read and checked as above.
        """
        decode = cdr.decoder_for(msg_type)
        if decode is None:
            return self.create_subscription(msg_type, topic, callback, qos)

        def take(data):
            if fast is not None and fast(data):
                return
            try:
                view = decode(data)
            except InterfaceError as exc:
                self.reject(what, exc)
                return
            callback(view)
        return self.create_subscription(msg_type, topic, take, qos, raw=True)

    def create_values_subscription(self, topic, callback, qos, what,
                                   field='position'):
        """
        Subscribe to a per-sample ``JointState`` input of the node's joints.

        ``callback(k, values, epoch, view)``: sample ``k``, the ``field``
        values in joint order (a fresh float array), the message's epoch
        id (:func:`interfaces.epoch_of`) and its view, or None when it was
        taken on the fast path.  A message is validated in full
        (:func:`.layouts.unpack_joint_values`; a failure is rejected
        under ``what``) until one in the node's joint order has been
        seen; from then on, messages of that stream's layout (the same
        bytes but for the stamp and the values: :class:`cdr.JointStateStream`)
        are read where their stamp and values lie, and any other message
        takes the full path again.  Both paths give the same arguments.
        """
        stream = cdr.JointStateStream()
        joints = self.joints
        ts_ns = self.ts_ns
        known = []                   # the learnt stream's epoch id

        def fast(data):
            got = stream.read(data) if known else None
            if got is None:
                return False
            k, rest = divmod(got[0], ts_ns)
            if rest:
                return False         # the full path says why
            callback(k, np.array(got[1], dtype=float), known[0], None)
            return True

        name = self.resolve_topic_name(topic)

        def full(view):
            found = self.peers.verdict(what, name, view)
            if any(m.refuse for m in found):
                return
            try:
                k, vals = itf.unpack_joint_values(view, joints, ts_ns, field)
            except InterfaceError as exc:
                self.reject(what, exc)
                return
            # Learn the layout of a stream in joint order with only the
            # one field (a robot's joint_states with all three stays on
            # the full path), of a writer that fits (one that does not
            # stays there too, counted per message).
            raw = getattr(view, 'raw', None)
            if raw is not None and not found and \
                    list(view.name) == joints and \
                    len(view.position) + len(view.velocity) + \
                    len(view.effort) == len(joints) and \
                    stream.learn(raw, field, len(joints)):
                known[:] = [itf.epoch_id(stream.frame_id)]
            callback(k, vals, itf.epoch_of(view), view)
        return self.create_raw_subscription(JointState, topic, full, qos,
                                            what, fast=fast)

    def on_reset(self):
        """Return to the initial state; return a message for the reply."""
        return 'reset'

    def within(self, what, values, limit):
        """
        Return whether every |value| is at most the parameter ``limit``.

        Otherwise the input is rejected (counted under ``what``, logged
        with the largest value) before it reaches any state.
        """
        peak = float(np.abs(values).max())
        bound = self.params[limit]
        if peak > bound:
            self.reject(what, '|value| %.3g beyond %s %.3g'
                        % (peak, limit, bound))
            return False
        return True

    def plausible(self, what, k, count=1):
        """
        Return whether input ``what`` at sample ``k`` is plausible.

        Its stamp must lie within ``stamp_window`` samples of the input's
        stream (:class:`ff_snap_ros.core.stamps.StampGate`) and it may
        carry at most ``stamp_window`` samples; otherwise it is rejected
        (counted, logged) and the node's state is untouched.
        """
        window = self.params['stamp_window']
        if count > window:
            self.reject(what, '%d samples in one message (at most %d)'
                        % (count, window))
            return False
        gate = self._gates.get(what)
        if gate is None:
            gate = self._gates[what] = StampGate(window, window)
        reason = gate.check(k)
        if reason is not None:
            self.reject(what, reason)
            return False
        return True

    def new_epoch(self, what, msg):
        """
        Return whether input ``what`` comes from a new epoch (a restart).

        Loop messages carry their epoch in ``header.frame_id``
        (``interfaces.epoch_of``): the plant's run on what the plant
        publishes and on what serves that run, the writer's process
        otherwise.  When it changes, the writer has
        restarted or begun a new run: the input's stamp gate is reset (its
        stamps start anew), the change is counted and logged, and the
        caller drops what it holds from the old epoch.  The first epoch
        seen is not a change.
        """
        return self.new_epoch_id(what, itf.epoch_of(msg))

    def new_epoch_id(self, what, epoch):
        """Return :meth:`new_epoch` of a message whose epoch id is ``epoch``."""
        old = self._epochs.get(what)
        if old == epoch:
            return False
        self._epochs[what] = epoch
        if old is None:
            return False
        self._gates.pop(what, None)
        self.epoch_changes[what] += 1
        self.get_logger().info(
            '%s: new epoch %r (was %r): its writer restarted or began a new '
            'run; data of the old epoch dropped' % (what, epoch, old))
        return True

    def plant_began_run(self, epoch, inputs):
        """
        Mark what ``inputs`` still send of the plant's previous run.

        Called when the plant's epoch changed to ``epoch`` (a restart or a
        reset: the plant is back at its initial state).  Every input whose
        epoch is another one (the old run's, or its writer's own) is still
        of the run before: the tail of its old stream is refused (see
        :meth:`of_previous_run_id`) until its writer follows the plant to a
        new epoch.  A writer that has not followed after ``stamp_window``
        of the plant's samples does not follow the plant's epochs (an
        outside writer): its epoch is then accepted again, with a warning
        (:meth:`plant_sample`).
        """
        left = self.params['stamp_window']
        for what in inputs:
            old = self._epochs.get(what)
            if old is not None and old != epoch:
                self._previous_run[what] = [old, left]

    def of_previous_run_id(self, what, epoch):
        """
        Return whether input ``what`` of ``epoch`` is of the previous run.

        Such a message is refused and counted (``rejected.<what>``); the
        caller drops it.  A message of another epoch ends the mark.
        """
        mark = self._previous_run.get(what)
        if mark is None:
            return False
        if epoch != mark[0]:
            del self._previous_run[what]
            return False
        self.reject(what, "of the plant's previous run (epoch %r): its "
                    'writer has not followed the new run yet' % mark[0])
        return True

    def plant_sample(self):
        """Count one sample of the plant's run against the marks."""
        if not self._previous_run:
            return
        for what in list(self._previous_run):
            mark = self._previous_run[what]
            mark[1] -= 1
            if mark[1] <= 0:
                del self._previous_run[what]
                self.get_logger().warn(
                    '%s still of epoch %r %d samples into the plant\'s new '
                    'run: its writer does not follow the plant; accepted '
                    'again' % (what, mark[0], self.params['stamp_window']))

    def diagnostic_values(self):
        """Return the node's own figures for /diagnostics (name: number)."""
        return {}

    def diagnostic_status(self):
        """Return the node's DiagnosticStatus: deadlines and counters."""
        level, message, stats = self.deadlines.report()
        values = dict(stats)
        values.update(('rejected.%s' % k, v)
                      for k, v in sorted(self.counters.items()))
        values['rejected'] = self.rejected
        values.update(('epoch_changes.%s' % k, v)
                      for k, v in sorted(self.epoch_changes.items()))
        values.update(self.peers.values())
        values.update(self.diagnostic_values())
        for wait in self.lockstep_waits:
            values.update(wait.values())
        values.update(self.scheduling)
        values.update(scheduling.GC_WATCH.values())
        given_up = sum(w.failed_in_run for w in self.lockstep_waits)
        if given_up:
            # A lockstep input given up on: the run is not the experiment.
            level = DiagnosticStatus.ERROR[0]
            message = 'run incomplete: %d lockstep input(s) given up on ' \
                '(lockstep_wait_limit; see the log): %s' % (given_up, message)
        kinds = self.peers.since_last()
        if kinds:
            # A peer that does not fit: the loop is not the experiment.
            level = DiagnosticStatus.ERROR[0]
            message = 'mismatch with a peer (%s; see the log): %s' % (
                ', '.join(kinds), message)
        status = DiagnosticStatus()
        status.level = bytes([level])
        status.name = '%s: deadlines' % self.get_fully_qualified_name()
        status.message = message
        status.hardware_id = self.get_fully_qualified_name()
        status.values = [KeyValue(key=k, value=_fmt(v))
                         for k, v in values.items()]
        return status

    def publish_diagnostics(self):
        """Publish the report on /diagnostics."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostic_status()]
        self._pub_diag.publish(msg)

    def shutdown_summary(self):
        """Return the one-line shutdown summary."""
        extra = self.diagnostic_values()
        gc_ = scheduling.GC_WATCH
        parts = [self.deadlines.summary(),
                 'rejected %d %s' % (self.rejected, dict(self.counters)),
                 '%s, gc pauses > 1 ms %d (max %.1f ms)'
                 % (self.scheduling['scheduler'], gc_.over_1ms, gc_.max_ms)]
        if self.peers.counts:
            parts.append('mismatch %s' % dict(self.peers.counts))
        given_up = sum(w.failures for w in self.lockstep_waits)
        if given_up:
            parts.append('lockstep inputs given up on %d (a run incomplete)'
                         % given_up)
        if extra:
            parts.append(', '.join('%s %s' % (k, _fmt(v))
                                   for k, v in extra.items()))
        return '%s: %s' % (self.get_name(), '; '.join(parts))

    def fine_packer_for(self, wire=False):
        """Return a fine-grid stream in this node's layout and batch."""
        return itf.FinePacker(self.joints, self.ts_ns, self.h_ns,
                              self.fine_layout, self.params['fine_batch'],
                              wire)

    def on_shutdown(self):
        """Flush what the node holds (override; called once at stop)."""

    def _check_sim_clock(self):
        """Say once if sim time has not begun: no /clock has come."""
        self._clock_watch.cancel()          # once
        if now_ns(self) == 0:
            self.get_logger().warn(
                'use_sim_time is true, but no /clock has come in %.0f s: '
                "this node's ROS clock stands at 0, and nothing on it runs. "
                'Start the plant in lockstep (plant_simulator_node --ros-args'
                ' -p mode:=lockstep publishes /clock), or set '
                'use_sim_time:=false to run on the wall clock'
                % SIM_CLOCK_WAIT)

    def abandon(self):
        """Undo what start-up made (the logger's empty run), no summary."""
        if not self._shut:
            self._shut = True
            self.on_shutdown()

    def shutdown(self):
        """Stop cleanly: flush, then print the summary (idempotent)."""
        if self._shut:
            return
        self._shut = True
        self.on_shutdown()
        self.get_logger().info(self.shutdown_summary())

    def _on_reset_service(self, request, response):
        response.message = self.on_reset()
        response.success = True
        return response

    def _on_matched_service(self, request, response):
        response.success = True
        response.message = json.dumps(matched_endpoints(self))
        return response

    @classmethod
    def main(cls, args=None):
        """Run the node with the Jazzy idiom; return the exit code."""
        return run(cls, args)


class LockstepWait:
    """
    Lockstep's wait for one input of one sample: waited for, never replaced.

    In lockstep no wall-clock timeout may change a value: a node that
    replaced a late input (feedback with u_ff = 0, the plant holding its
    last input) would make the result depend on how loaded the machine
    or how lossy the link was.  So the node waits.  Its timer, due at the
    node's ``input_timeout``, calls :meth:`overdue`: the wait is warned
    (throttled) and shown on ``/diagnostics`` (:meth:`values`: the sample
    and the seconds so far), and the timer is due again a second later;
    only after ``lockstep_wait_limit`` (:data:`WAIT_LIMIT`) is the input
    given up on, loudly: an ERROR, counted (``wait_failures.<input>``),
    and the node's report says that the run is incomplete
    (:meth:`LoopNode.diagnostic_status`) until the next run begins
    (:meth:`new_run`).
    """

    def __init__(self, node, what):
        self.node = node
        self.what = what
        self.limit = node.params['lockstep_wait_limit']
        self.k = None                 # the sample waited on
        self.late = False             # ... past input_timeout
        self._t0 = None
        self.failures = 0             # inputs given up on, all runs
        self.failed_in_run = 0        # ... in the current run

    def begin(self, k):
        """Begin the wait for sample ``k``'s input (its clock starts)."""
        self.k, self._t0, self.late = k, time.monotonic(), False

    def end(self):
        """End the wait: the input came, or the sample went."""
        self.k, self.late = None, False

    def new_run(self):
        """Begin a new run: none of its inputs given up on yet."""
        self.failed_in_run = 0

    def waited(self):
        """Return how long the current wait has lasted [s, wall]; 0: none."""
        return 0.0 if self.k is None else time.monotonic() - self._t0

    def overdue(self, action):
        """
        Say that the input is late; return the seconds to wait on, or None.

        None: the limit has run out, the input is given up on (ERROR,
        counted) and the caller does ``action`` (it says what, in the
        ERROR), as in real time.
        """
        waited = self.waited()
        if self.limit and waited >= self.limit:
            k = self.k
            self.failures += 1
            self.failed_in_run += 1
            self.end()
            self.node.warn_throttled('wait_failed.' + self.what, lambda: (
                'lockstep: %s of sample %d still missing after %.1f s '
                '(lockstep_wait_limit): given up on, %s; the run is '
                'incomplete (%d given up on so far)'
                % (self.what, k, waited, action, self.failures)),
                level='error')
            return None
        self.late = True
        self.node.warn_throttled('waiting.' + self.what, lambda: (
            'lockstep: %s of sample %d not here after %.1f s: waiting for '
            'it (a replacement would make the result depend on the wall '
            'clock); given up on after lockstep_wait_limit %g s'
            % (self.what, self.k, waited, self.limit)))
        return 1.0 if not self.limit else min(1.0, self.limit - waited)

    def values(self):
        """
        Return the wait's figures for /diagnostics.

        The sample waited on and for how long, once past input_timeout
        (-1 and 0 otherwise: a lockstep node waits a little at every
        sample), and the inputs given up on.
        """
        late = self.late and self.k is not None
        return {'lockstep_waiting.%s' % self.what: self.k if late else -1,
                'lockstep_waiting_s.%s' % self.what:
                    self.waited() if late else 0.0,
                'wait_failures.%s' % self.what: self.failures}


def _fmt(v):
    if isinstance(v, float):
        return '%.6g' % v
    return str(v)


class PhaseLockedTimer:
    """
    Call ``callback(k, lateness, skipped)`` at every sample ``k Ts``.

    An rclpy timer keeps the phase of the instant it was (re)started: a
    periodic timer started by a callback that itself ran late would tick
    that much late for ever (on a loaded 2-core machine 0.2-0.6 ms at
    every sample, the larger part of the plant's and the trajectory's
    lateness).  So each tick re-arms the timer for the next grid instant
    ``(k+1) Ts``, computed from the clock before the callback runs: the
    ticks stay on the grid, and a late tick never makes the next one late.
    The first tick comes the same way, at the grid instant after the timer
    is made.  The timer is created once and re-armed (period exchange and
    reset), never destroyed and created anew: rclpy defers destroying a
    timer that is in use, and a timer destroyed from its own callback was
    never freed (the clock's timer list grew without bound at 1 kHz).
    Each tick computes k from the clock, so a late tick serves the right
    sample; a tick for a sample already served (jitter) is ignored and
    counted; samples with no tick are passed as ``skipped``.

    Parameters
    ----------
    node : rclpy.node.Node
    period_ns : int
        The grid [ns].
    callback : callable
        ``callback(k, lateness_s, skipped)``.

    """

    def __init__(self, node, period_ns, callback):
        self.node = node
        self.period_ns = int(period_ns)
        self.callback = callback
        self.last_k = None
        self.jitter = 0
        self._timer = node.create_timer(self._wait(self._now()) * 1e-9,
                                        self._tick)

    def _now(self):
        return now_ns(self.node)

    def _wait(self, now):
        """Return the time from ``now`` to the next grid instant [ns], > 0."""
        return self.period_ns - now % self.period_ns

    def cancel(self):
        """Stop ticking."""
        self._timer.cancel()

    def _tick(self):
        now = self._now()
        try:
            self._timer.timer_period_ns = self._wait(now)
            self._timer.reset()
        except InvalidHandle:
            # The node was destroyed while this firing was already queued.
            return
        k = now // self.period_ns
        lateness_ns = now - k * self.period_ns
        if self.last_k is not None and k <= self.last_k:
            self.jitter += 1
            return
        skipped = 0 if self.last_k is None else k - self.last_k - 1
        self.last_k = k
        self.callback(k, lateness_ns * 1e-9, skipped)
