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
trajectory_node: publishes the snap-limited reference with preview.

Topics (relative, remappable)
    ``reference`` (out, JointTrajectory): samples ``k .. k + preview``.
    ``reference_fine`` (out, the fine-grid layout ``fine_layout``): exact
    r, r', r'' on the fine grid (for the logger), sent ahead in messages
    of up to ``fine_batch`` periods, as far as the last published sample
    (a period is final once its sample is published): up to ``preview +
    reference_batch - 1`` periods ahead.
    ``joint_states`` (in, JointState): the measurement: in
    ``sync:=measurement`` mode it triggers each sample (the lockstep
    handshake); in timer mode only the simulated plant's epoch is read
    from it (below; a robot's measurement is ignored).
    ``goal`` (in, JointTrajectory): a runtime goal, the type
    ros2_controllers' JointTrajectoryController takes on its topic.
    ``goal_status`` (out, action_msgs/GoalStatusArray): every goal's
    state, with its UUID and acceptance stamp (latched, depth 1).
    ``goal_events`` (out, diagnostic_msgs/DiagnosticStatus): one message
    per change of a goal: its UUID, the state and reason, the switch
    sample and the planned end time.

Runtime goals.  A goal is planned right after the tick that receives it
(so planning never delays a sample) and takes effect at the first sample
not yet published: the preview is the goal's latency.  Targets are
absolute positions; unnamed joints hold their current targets.  A goal
during a move preempts it, C^3 at the switch and within the bounds
(:mod:`ff_snap_ros.core.goals`).  The reference stays one continuous
stream: nothing downstream restarts.  ``~/reset`` aborts the goals and
restarts the planned ``moves``.  A goal whose arrival or motion would end
more than ``MAX_DURATION`` after its switch is rejected, as a planned
reference that long is.

Timing.  ``sync:=timer`` (default): a timer on the node's ROS clock (wall
time, or sim time with ``use_sim_time``), once per ``reference_batch``
samples (each tick sends a block; every sample if ``fine_batch`` is not
a multiple of it); the reference starts at the
first tick once ``reference`` and ``actuation_reference`` both have a
reader and no new one has matched for ``START_SETTLE`` (2 s), or once no
new one has matched for ``START_ALONE`` (5 s): at start-up, so that the
nodes started
just before get the move from its start, not from wherever it is when
discovery ends; after ``~/reset`` or a plant restart at once.
``sync:=measurement``: each measurement y[k] triggers sample k; the first
after start-up or ``~/reset`` starts the reference; a repeated or older
one is rejected and counted (only its stamp is read).  Either way,
when sample k is due the node has published every sample up to
``k + preview`` and the fine grid of period k.

The plant's runs.  When the measurement's epoch changes (the plant
restarted, or returned to its initial state by ``~/reset`` or
``~/start``), the reference restarts as on ``~/reset`` (at the next
measurement, or the next tick in timer mode; goals are aborted), and
what is published from then on carries the measurement's epoch: a
reference for the plant's new run, which downstream tells from the old
one.  Before the first change a timer-mode node tags its own epoch, and
its reference starts as said under Timing, whether or not a plant is
there.
Timer mode follows plant_simulator_node's epochs only (a ``frame_id``
that is a loop epoch id): a robot's ``joint_states`` are not read, and
its frame_id never restarts anything.

Parameters are validated as a whole by planning the reference; an invalid
or infeasible set is refused at start-up (exit 2) and at run time (the
change is rejected with the reason; the node keeps its reference).  An
accepted change takes effect at the next ``~/reset``.
"""

import collections
import math
import time

from action_msgs.msg import GoalStatusArray
from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import goals as gl
from ff_snap_ros.core import paper
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.core.errors import ConfigurationError, GoalRejected
from ff_snap_ros.nodes.base import ACTUATION_DELAY, FINE, LoopNode, now_ns, \
    PhaseLockedTimer, TIMING
from ff_snap_ros.nodes.common import (DATA_QOS, EVENTS_QOS, GOAL_QOS,
                                      INPUT_QOS, result, STATUS_QOS)
from ff_snap_ros.nodes.parameters import (Param, ParameterTable,
                                          per_joint_list)
from ff_snap_ros.nodes.peers import Mismatch

mv = paper.MOVE
_BOUND = dict(low=0.0, high=1e15, read_only=False)

#: The parameters that plan the reference (changeable; next ~/reset).
PLAN = (
    Param('moves', list(mv['moves']), 'Signed move distances [rad or m], '
          'run in order.  Empty ([]): no planned motion, the reference holds '
          'at start (goals move it; said at start-up).', low=-1e6, high=1e6,
          read_only=False, if_empty='empty'),
    per_joint_list('scale', 1.0, 'Per-joint factor on the distances.',
                   -1e6, 1e6, read_only=False),
    per_joint_list('start', 0.0, 'Per-joint start position [unit].', -1e9,
                   1e9, read_only=False),
    Param('v', mv['v'], 'Velocity bound [unit/s].', **_BOUND),
    Param('a', mv['a'], 'Acceleration bound [unit/s^2].', **_BOUND),
    Param('j', mv['j'], 'Jerk bound [unit/s^3].', **_BOUND),
    Param('d', mv['d'], 'Snap bound [unit/s^4].', **_BOUND),
    Param('dwell', mv['dwell'], 'Dwell after each move [s].', low=0.0,
          high=3600.0, read_only=False),
    Param('start_delay', mv['start_delay'], 'Rest before the first move '
          '[s].', low=0.0, high=3600.0, read_only=False),
    Param('repeat', mv['repeat'], 'Runs of the move list.', low=1,
          high=10000, read_only=False),
    Param('quantize', mv['quantize'], 'Round phases up to whole samples.',
          read_only=False),
)
PLAN_PARAMS = tuple(p.name for p in PLAN)

PARAMETERS = ParameterTable(
    TIMING, FINE,
    Param('preview', paper.PREVIEW, 'Samples published ahead of the due '
          'sample (>= the highest mr order, 4 by default).', low=0,
          high=1000),
    Param('reference_batch', paper.BLOCK, 'Samples per reference message: '
          'when the preview runs short, this many more go out at once (fewer'
          ' messages; a goal takes effect up to this many samples later); in'
          ' timer mode the node then wakes once per this many samples when '
          'fine_batch is a multiple of it [samples].', low=1, high=1000),
    Param('time_shift', 0.0, 'Reference evaluated at k Ts + shift [s] '
          '(Ts/2: the half-sample baseline).', low=-1.0, high=1.0),
    Param('sync', 'timer', "'timer' (ROS clock) or 'measurement' (lockstep"
          ' handshake on joint_states).'),
    ACTUATION_DELAY,
    Param('goal_frame', paper.GOAL_FRAME, 'Goals switch on multiples of '
          'this many samples from the reference start (the mr frames: 4 '
          'for orders 2 and 4).', low=1, high=1000, read_only=False),
    per_joint_list('position_min', -math.inf, 'Lowest goal target per '
                   'joint [unit]; the motion to it stays above too.',
                   -math.inf, math.inf, read_only=False),
    per_joint_list('position_max', math.inf, 'Highest goal target per '
                   'joint [unit]; the motion to it stays below too.',
                   -math.inf, math.inf, read_only=False),
    PLAN,
)

#: Timer mode, at start-up: the reference starts once it has readers and
#: no new one has matched for this long, or after the second time with
#: none [s, wall].
START_SETTLE = 2.0
START_ALONE = 5.0

#: Goals received and not yet planned (they are planned after the next
#: tick); one more is rejected.
MAX_PENDING = 8

SYNCS = ('timer', 'measurement')


#: Bounds on the cost of one plan, checked before planning: moves run in
#: all (the list times repeat), and the reference's length [s].
MAX_MOVES = 100000
MAX_DURATION = 1e6


#: The goal targets' limits (changeable, checked at every change).
LIMITS = ('position_min', 'position_max')


def check_limits(values, joints):
    """
    Check ``position_min`` and ``position_max``: one entry per joint.

    A list of another length would only fail when a goal is checked
    against it (an exception in the tick), so it is refused when set.
    """
    for name in LIMITS:
        if len(values[name]) != len(joints):
            raise ConfigurationError(
                '%s must have one entry per joint (%d), got %d'
                % (name, len(joints), len(values[name])))


def reference_from(values, ts):
    """
    Plan the reference from the node's parameter values (or raise).

    The cost is bounded before anything is allocated: at most
    ``MAX_MOVES`` moves in all; a reference longer than ``MAX_DURATION``
    seconds (tiny bounds, long dwells) is refused after the (cheap,
    closed-form) planning.
    """
    moves = list(values['moves'])       # empty: a hold at the start
    if len(moves) * values['repeat'] > MAX_MOVES:
        raise ConfigurationError(
            'moves x repeat = %d moves; at most %d'
            % (len(moves) * values['repeat'], MAX_MOVES))
    try:
        ref = tr.plan_joints(
            len(values['joints']), moves, values['v'], values['a'],
            values['j'], values['d'], scale=list(values['scale']),
            start=list(values['start']), dwell=values['dwell'],
            delay=values['start_delay'] + values['actuation_delay'],
            repeat=values['repeat'], ts=ts,
            quantize=values['quantize'])
    except RuntimeError as exc:
        # The planner's root finders can fail to converge on extreme
        # bound ratios: an input the node refuses, not a crash.
        raise ConfigurationError('no plan for these bounds: %s' % exc) \
            from None
    if not ref.duration <= MAX_DURATION:
        raise ConfigurationError(
            'the reference lasts %.3g s; at most %.3g s (check the bounds '
            'and the dwell)' % (ref.duration, MAX_DURATION))
    return ref


class TrajectoryNode(LoopNode):
    """Reference publisher; see the module docstring."""

    NAME = 'trajectory_node'
    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = self.params
        self.preview = p['preview']
        self.reference_batch = p['reference_batch']
        self.time_shift = p['time_shift']
        self.actuation_delay = p['actuation_delay']
        self.sync = p['sync']
        if self.sync not in SYNCS:
            raise ConfigurationError('sync must be one of %s, got %r'
                                     % (SYNCS, self.sync))
        check_limits(p, self.joints)
        self.base = reference_from(p, self.ts)
        self.reference = gl.GoalReference(self.base)
        self._next_reference = None
        self.goals = gl.GoalTracker()
        self._pending = collections.deque()
        self._accepted = 0
        self._told_ignored = False
        self.add_on_set_parameters_callback(self._on_set)
        self._create_reference_publishers()
        self.epoch = None            # index of the reference's t = 0
        self.published = None        # last sample index published
        self.last_tick = None
        self._fine_offsets = np.arange(self.substeps) * (self.ts
                                                         / self.substeps)
        self._fine = self.fine_packer_for()
        self.next_fine = None        # first period whose fine grid is due
        self._create_goal_endpoints()
        # The epoch of what is published: the plant's run (from each
        # measurement in lockstep, from the first change of the plant's
        # epoch in timer mode), this process's before.
        self.run_epoch = self.session
        self._plant_frame = None     # timer mode: the plant run followed
        self._readers = (0, time.monotonic())   # (count, since) before start
        self._create_timing(p)
        self.get_logger().info(
            'reference: %d joints, %.3f s, preview %d, sync %s'
            % (len(self.joints), self.reference.duration, self.preview,
               self.sync))
        if not p['moves']:
            self.get_logger().info('moves is empty: no planned motion, the '
                                   'reference holds at start until a goal '
                                   'moves it')

    def _create_timing(self, p):
        """Subscribe to the measurement; in timer mode, start the timer."""
        # Volatile: a restarted node must not tick on the history of a
        # transient-local writer, only on live measurements.  In timer mode
        # the measurement only tells when the plant begins a new run.
        if self.sync == 'measurement':
            self.create_values_subscription('joint_states',
                                            self._on_measurement, INPUT_QOS,
                                            'measurement')
        else:
            self._measurement_topic = self.resolve_topic_name('joint_states')
            self.create_raw_subscription(JointState, 'joint_states',
                                         self._follow_plant, INPUT_QOS,
                                         'measurement')
        if self.sync != 'measurement':
            # One wake per block: each tick publishes a block of samples
            # and the fine grids then final (a fine batch is whole blocks).
            self.stride = self.reference_batch \
                if p['fine_batch'] % self.reference_batch == 0 else 1
            self.timer = PhaseLockedTimer(self, self.stride * self.ts_ns,
                                          self._on_block_tick)

    def _create_goal_endpoints(self):
        """Goals in; their status array and events out."""
        self.create_subscription(JointTrajectory, 'goal', self._on_goal,
                                 GOAL_QOS)
        self.pub_status = self.create_publisher(GoalStatusArray,
                                                'goal_status', STATUS_QOS)
        self.pub_events = self.create_publisher(DiagnosticStatus,
                                                'goal_events', EVENTS_QOS)

    def _create_reference_publishers(self):
        """r(k Ts), r(k Ts + D) with preview, and r(t) on the fine grid."""
        self.pub = self.create_publisher(JointTrajectory, 'reference',
                                         DATA_QOS)
        self.pub_act = self.create_publisher(
            JointTrajectory, 'actuation_reference', DATA_QOS)
        self.pub_fine = self.create_publisher(self.fine_type,
                                              'reference_fine', DATA_QOS)

    @classmethod
    def endpoints(cls, params):
        """Publish r with preview and on the fine grid; read goals and y."""
        return ('reference', 'actuation_reference', 'reference_fine',
                'goal_status', 'goal_events'), ('goal', 'joint_states')

    def _plan_values(self, overrides=None):
        values = {n: self.get_parameter(n).value for n in PLAN_PARAMS}
        values['joints'] = self.joints
        values['actuation_delay'] = self.actuation_delay
        for p in overrides or ():
            values[p.name] = p.value
        return values

    def _on_set(self, params):
        names = {p.name for p in params}
        if not names & set(PLAN_PARAMS + LIMITS):
            return result(True)
        try:
            # The table's ranges first (rclpy checks no list elements).
            PARAMETERS.check({p.name: p.value for p in params
                              if p.name in PLAN_PARAMS + LIMITS})
            if names & set(LIMITS):
                limits = {n: self.get_parameter(n).value for n in LIMITS}
                limits.update((p.name, p.value) for p in params
                              if p.name in LIMITS)
                check_limits(limits, self.joints)
            ref = None
            if names & set(PLAN_PARAMS):
                ref = reference_from(self._plan_values(params), self.ts)
        except (ValueError, TypeError) as exc:
            self.get_logger().warn('parameter change rejected: %s' % exc)
            return result(False, str(exc))
        if ref is not None:
            self._next_reference = ref
            self.get_logger().info('new reference accepted (%.3f s); it '
                                   'starts at the next ~/reset'
                                   % ref.duration)
        return result(True)

    def on_reset(self, reason='~/reset'):
        """Restart the reference (the accepted new one, if any), at once."""
        self._readers = None         # no more waiting for readers to match
        if self._next_reference is not None:
            self.base = self._next_reference
            self._next_reference = None
        self.reference = gl.GoalReference(self.base)
        while self._pending:
            gid, _ = self._pending.popleft()
            self._publish_goals(self.goals.reject(
                gid, self._now_ns(), '%s before it was planned' % reason))
        self._publish_goals(self.goals.abort(reason))
        self.epoch = None
        self.published = None
        self.last_tick = None
        self.next_fine = None
        return 'reference restarts at the next sample'

    # -- publishing ----------------------------------------------------------

    def states(self, times):
        """Exact reference states at relative times, shape (T, J, 5)."""
        return np.transpose(self.reference.evaluate(times), (1, 0, 2))

    def sample_times(self, first, last):
        """Relative times of samples first..last (with the time shift)."""
        krel = np.arange(first - self.epoch, last - self.epoch + 1)
        return krel * self.ts + self.time_shift

    def fine_times(self, k):
        """Relative times of the fine grid of period k."""
        return (k - self.epoch) * self.ts + self._fine_offsets

    def tick(self, k):
        """Sample k is due: publish up to k + preview and the fine grids."""
        if self.epoch is None:
            self.epoch = k
            self.published = k - 1
            self.next_fine = k
        if self.last_tick is not None and k <= self.last_tick:
            return
        self.last_tick = k
        first = self.published + 1
        last = k + self.preview
        if last >= first:              # the preview runs short: a batch
            last += self.reference_batch - 1
        periods = self._fine_periods(k, max(last, self.published))
        # One exact evaluation for the new samples (on the measurement
        # grid and on the actuation grid) and the fine grids.
        n_new = max(0, last - first + 1)
        times = []
        if n_new:
            at = self.sample_times(first, last)
            times = [at, at + self.actuation_delay]
        times += [self.fine_times(kk) for kk in periods]
        x = self.states(np.concatenate(times)) if times else None
        if n_new:
            frame = self.frame(self.run_epoch)
            msg = itf.wire_reference(self.joints, first, self.ts_ns,
                                     x[:n_new], frame)
            self.pub.publish(msg)
            if self.actuation_delay:
                msg = itf.wire_reference(self.joints, first, self.ts_ns,
                                         x[n_new:2 * n_new], frame)
            self.pub_act.publish(msg)
            self.published = last
            x = x[2 * n_new:]
        n = self.substeps
        msgs = []
        for i, kk in enumerate(periods):
            msgs += self._fine.add(kk, x[i * n:(i + 1) * n, :, :3],
                                   self.frame(self.run_epoch))
        for msg in msgs + self._fine.flush():
            self.pub_fine.publish(msg)
        self._publish_goals(self.goals.advance((k - self.epoch) * self.ts))
        while self._pending:
            self._plan(*self._pending.popleft())

    def _fine_periods(self, k, final):
        """
        Return the periods whose fine grid goes out at tick k.

        Period p is final once sample p is published (a goal switches at a
        later sample), so the grids go out ahead, in whole batches; at
        the latest, period k goes out at its own tick.  After a jump of
        the timer at most 100 missed periods are sent.
        """
        first = max(self.next_fine, k - 100)
        batch = self._fine.batch
        end = first - 1 + (final - first + 1) // batch * batch
        if end < k:
            end = final
        self.next_fine = max(self.next_fine, end + 1)
        return list(range(first, end + 1))

    # -- goals -------------------------------------------------------------

    def _now_ns(self):
        return now_ns(self)

    def _on_goal(self, msg):
        gid, _ = itf.goal_id_of(msg)
        try:
            targets, earliest, ignored = itf.unpack_goal(
                msg, self.joints, gl.MAX_POINTS)
            if earliest.max() > MAX_DURATION:
                raise GoalRejected('goal arrives %.3g s after the switch; at '
                                   'most %.3g s' % (earliest.max(),
                                                    MAX_DURATION))
            goal = gl.Goal(targets, earliest)
            if self.goals.known(gid) or any(g == gid for g, _ in
                                            self._pending):
                # Not recorded: the id belongs to the earlier goal.
                self.reject('goal', 'goal id already used')
                self.pub_events.publish(itf.pack_goal_event(
                    gl.GoalRecord(gid, self._now_ns(), 'rejected',
                                  'goal id already used'),
                    self.get_fully_qualified_name(), {}))
                return
            if len(self._pending) >= MAX_PENDING:
                raise GoalRejected('%d goals already wait to be planned'
                                   % MAX_PENDING)
        except (itf.InterfaceError, GoalRejected) as exc:
            self._reject_goal(gid, str(exc))
            return
        if ignored and not self._told_ignored:
            self._told_ignored = True
            self.get_logger().info(
                'goal velocities, accelerations and efforts are ignored: '
                'the planner sets them (docs/interfaces.md)')
        self._pending.append((gid, goal))

    def _reject_goal(self, gid, reason):
        self.reject('goal', reason)
        self._publish_goals(self.goals.reject(gid, self._now_ns(), reason))

    def switch_sample(self):
        """
        Return the first sample (relative) a goal planned now may change.

        The first sample not yet published (later by the time shift, if
        positive), rounded up to a multiple of ``goal_frame``.
        """
        first = self.published + 1 - self.epoch
        if self.time_shift > 0:
            first += int(math.ceil(self.time_shift / self.ts))
        frame = self.get_parameter('goal_frame').value
        return -(-first // frame) * frame

    def _plan(self, gid, goal):
        """Plan one goal at the next unpublished sample, or reject it."""
        k_rel = self.switch_sample()
        p = {n: self.get_parameter(n).value for n in
             ('v', 'a', 'j', 'd', 'position_min', 'position_max',
              'quantize')}
        # The first instant still to evaluate: nothing before it is needed,
        # and nothing from it on may change before the switch.
        keep = (self.last_tick + 1 - self.epoch) * self.ts
        keep = min(keep, (self.published + 1 - self.epoch) * self.ts
                   + self.time_shift)
        t0 = time.perf_counter()
        try:
            # On the actuation grid: sample k_rel of actuation_reference.
            plan = gl.plan_goal(self.reference, goal,
                                k_rel * self.ts + self.actuation_delay,
                                (p['v'], p['a'], p['j'], p['d']),
                                (p['position_min'], p['position_max']),
                                ts=self.ts, quantize=p['quantize'],
                                keep=keep)
        except GoalRejected as exc:
            self._reject_goal(gid, str(exc))
            return
        if not plan.end - plan.switch <= MAX_DURATION:
            # As for the planned reference: a target out of all proportion
            # to the bounds would leave the reference moving for ever.
            self._reject_goal(gid, 'the motion lasts %.3g s; at most %.3g s'
                              % (plan.end - plan.switch, MAX_DURATION))
            return
        planning = time.perf_counter() - t0
        self.reference = plan.reference.forget_before(keep)
        self._accepted += 1
        self._publish_goals(self.goals.accept(gid, self._now_ns(), plan),
                            plan=plan, k_rel=k_rel, planning=planning)
        self.get_logger().info(
            'goal %s accepted: %s, switch at sample %d, arrival in %.3f s'
            % (gl.uuid_text(gid), plan.method, self.epoch + k_rel,
               plan.end - plan.switch))

    def _publish_goals(self, changed, plan=None, k_rel=None, planning=None):
        """Publish the status array and one event per changed goal."""
        if not changed:
            return
        self.pub_status.publish(itf.pack_goal_status(
            self.goals.records, lambda r: r.received))
        for rec in changed:
            values = {'state': rec.state}
            if rec.state == 'accepted' and plan is not None:
                ts_ns = self.ts_ns
                values.update(
                    switch_sample=self.epoch + k_rel,
                    switch_sample_relative=k_rel,
                    end_time_ns=self.epoch * ts_ns + int(round(
                        plan.end * 1e9)),
                    end_relative_s=repr(plan.end),
                    arrivals_relative_s=' '.join(repr(a) for a in
                                                 plan.arrivals),
                    method=plan.method, candidates=plan.candidates,
                    planning_ms='%.3f' % (planning * 1e3))
            self.pub_events.publish(itf.pack_goal_event(
                rec, self.get_fully_qualified_name(), values))

    def diagnostic_values(self):
        """Goals accepted, and the one executing (if any)."""
        active = [r for r in self.goals.records if r.state in gl.ACTIVE]
        return {'goals_accepted': self._accepted,
                'goals_active': len(active)}

    def _on_block_tick(self, block, lateness, skipped):
        """Timer mode: the first sample of ``block`` (of ``stride``) is due."""
        self._on_tick(block * self.stride, lateness, skipped * self.stride)

    def _on_tick(self, k, lateness, skipped):
        """Timer mode: sample k is due; its lateness is on the ROS clock."""
        self.deadlines.record(lateness)
        self.deadlines.miss(skipped)
        if self._readers is not None and not self._readers_settled(k):
            return                     # the reference has not started
        self.tick(k)

    def _readers_settled(self, k):
        """
        Return whether the reference may start: its readers are matched.

        True once ``reference`` and ``actuation_reference`` both have a
        reader (feedback's and feedforward's) and no new one has matched
        for :data:`START_SETTLE`, or once no new one has matched for
        :data:`START_ALONE` (a loop without one of them: JTC's path has no
        feedback_node); the readers are counted while the reference waits
        for its first start; said at INFO then.
        """
        ref = self.pub.get_subscription_count()
        act = self.pub_act.get_subscription_count()
        n = ref + act
        now = time.monotonic()
        if n != self._readers[0]:
            self._readers = (n, now)
        if now - self._readers[1] < (START_SETTLE if ref and act
                                     else START_ALONE):
            return False
        self._readers = None           # started: later restarts at once
        self.get_logger().info(
            'reference starts at sample %d (%d reader(s) of reference and '
            'actuation_reference); its first move after %g s'
            % (k, n, self.get_parameter('start_delay').value
               + self.actuation_delay))
        return True

    def in_real_time(self):
        """Return whether the reference runs on the timer (sync timer)."""
        return self.params['sync'] == 'timer'

    def peer_rules(self, what, timing):
        """Compare the plant's mode and D with this node's sync and D."""
        if what != 'measurement' or 'mode' not in timing:
            return []                  # not the simulated plant
        out = []
        if timing['mode'] == 'lockstep' and self.sync == 'timer' and \
                not self.on_sim_time:
            out.append(Mismatch(
                'mode', "runs in lockstep (mode 'lockstep': it counts its "
                'samples on the simulated clock), this node on the wall '
                "clock (sync 'timer'): set sync:=measurement here, or "
                'mode:=realtime there'))
        theirs = timing.get('actuation_delay')
        mine = int(round(self.actuation_delay * 1e9))
        if theirs is not None and theirs != mine:
            out.append(Mismatch(
                'actuation_delay', 'applies u[k] from k Ts + %g s, this node'
                ' plans moves and actuation_reference for %g s: set '
                'actuation_delay:=%g here, or actuation_delay:=%g there '
                '(docs/actuation.md)' % (theirs * 1e-9, mine * 1e-9,
                                         theirs * 1e-9, mine * 1e-9),
                refuse=False))
        return out

    def _follow_plant(self, msg):
        """Timer mode: restart when the simulated plant begins a new run."""
        if not self.peer_ok('measurement', self._measurement_topic, msg):
            return
        frame = msg.header.frame_id
        if frame == self._plant_frame or not itf.is_loop_epoch(frame):
            return              # the same run, or not the simulator's
        try:
            itf.unpack_joint_values(msg, self.joints, self.ts_ns)
        except itf.InterfaceError as exc:
            self.reject('measurement', exc)
            return
        self._plant_frame = frame
        if self.new_epoch('measurement', msg):
            self.on_reset('the plant began a new run')
            self.run_epoch = itf.epoch_of(msg)

    def _on_measurement(self, k, _, epoch, msg):
        if self.new_epoch_id('measurement', epoch):
            # The plant restarted or was reset: its new run gets a
            # reference from the start.
            self.on_reset('the plant began a new run')
        self.run_epoch = epoch
        if not self.plausible('measurement', k):
            return
        if self.last_tick is not None and k <= self.last_tick:
            self.reject('measurement', 'repeated or old sample %d (at %d): '
                        'ignored' % (k, self.last_tick))
            return
        t0 = time.perf_counter()
        self.tick(k)
        # Measurement mode: the response time from y[k] to r published.
        self.deadlines.record(time.perf_counter() - t0)


def main(args=None):
    """Run trajectory_node."""
    return TrajectoryNode.main(args)


if __name__ == '__main__':
    raise SystemExit(main())
