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
plant_simulator_node: the multi-modal stage, simulated exactly.

Topics (relative, remappable)
    ``effort_command`` (in, Float64MultiArray): one effort per joint, the
    layout ros2_control's effort controllers accept.  A non-finite or
    wrong-length command is rejected with a logged reason; the last valid
    input is kept.
    ``joint_states`` (out, JointState): measurement y[k], stamp k Ts.
    ``output_fine`` (out, the fine-grid layout ``fine_layout``): the true
    y(t) on the fine grid, ``fine_batch`` periods a message (the last,
    shorter one when a run ends), for the logger.
    ``/clock`` (out, rosgraph_msgs/Clock): in lockstep mode only, while it
    has a subscriber.

Lockstep mode (``mode:=lockstep``, :class:`LockstepEngine`).  The
simulator owns time.  For each sample k it publishes ``/clock = k Ts``
and y[k], then waits for the command.  The first valid command received
after y[k] is u[k]; the plant integrates [k Ts, (k+1) Ts) exactly,
publishes the fine grid of that period and moves on.  It waits for u[k]
whatever the wall clock says: no timeout may change a value (a held input
would make the result depend on how loaded the machine or how lossy the
link was).  A command not here after ``input_timeout`` seconds (wall
time) is warned as awaited and shown on /diagnostics; only after
``lockstep_wait_limit`` is it given up on, loudly: an ERROR, counted in
``missed_inputs``, the run reported incomplete, and the plant holds the
last input and moves on: never a hang, never a crash
(``input_timeout:=0`` waits forever, unreported, for debugging).  A run
starts with ``~/start`` (or, with ``autostart``, once ``effort_command``
has a publisher and ``joint_states`` a subscriber) and lasts ``samples``
samples (0: forever).  ``~/reset``
stops the run and returns the plant to its initial state; sample
indices keep counting, so the clock never runs backwards.

Real-time mode (the default, :class:`RealtimeEngine`: a robot computer
runs on the wall clock).  A timer at Ts on the ROS clock publishes y[k]
and every fine-grid period completed before it; an input is held from
the instant it arrives, and the state is propagated exactly
between input changes by the closed forms of
:class:`ff_snap_ros.core.realtime.RealtimePlant` (no matrix exponential
per point).  Coulomb friction and the one-sample delay are lockstep options
and are refused in real time.  ``~/reset`` returns the plant to its initial
state at once; it goes on running.  A command that arrives after the reset
but before the new run's first measurement answers a measurement of the
run before: it is not applied (counted in ``commands_before_run``), the
plant starts its new run at rest with no input.

Epochs.  ``joint_states`` and ``output_fine`` carry the epoch of the
plant's run in ``header.frame_id`` (docs/interfaces.md, "Restarts").  Every
return to the initial state begins a new run with a new epoch: the process
start, ``~/reset`` and (lockstep) ``~/start`` or autostart.  A jump of the
plant's state is thus always a new epoch, on which the rest of the loop
restarts (trajectory_node its reference, feedback_node K, the logger a new
run), exactly as when the plant process restarts: nothing downstream acts
on the state of the run before.

Topic-based hardware (``command_interface:=topic_based``, real time
only).  The plant takes commands the way ros2_control's
``joint_state_topic_hardware_interface/JointStateTopicSystem`` sends them
and publishes the states it reads back, on the plugin's default topics:
``joint_commands_topic`` (in, JointState, default
``/robot_joint_commands``): ``name`` in any order, one ``effort`` per name,
``position`` and ``velocity`` empty; ``joint_states_topic`` (out,
JointState, default ``/robot_joint_states``): at every sample, the fields
of ``state_interfaces``, each with one finite value per joint (position =
y[k] as measured, velocity = y'(k Ts), effort = the input held at k Ts).
A command acts from its arrival; its stamp (the controller's ``now()``,
not on the grid) only has to lie within ``stamp_window`` samples of the
arrival and not be older than the last one accepted (zero: "now"); the
last accepted message again (same stamp, same efforts) is a replay and is
refused.  A
command whose efforts are all NaN (command interfaces no controller has
written yet) is counted in ``commands_unset`` and changes nothing.  The
Float64MultiArray ``effort_command`` is not read in this mode.
"""

import collections
import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.exceptions import NameValidationException
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import control
from ff_snap_ros.core import plant as pl
from ff_snap_ros.core.deadlines import DeadlineMonitor
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.core.realtime import RealtimePlant
from ff_snap_ros.core.stamps import ArrivalStampCheck
from ff_snap_ros.nodes.base import ACTUATION_DELAY, FINE, LockstepWait, \
    LoopNode, now_ns, PhaseLockedTimer, TIMING, WAIT_LIMIT
from ff_snap_ros.nodes.common import DATA_QOS, INPUT_QOS
from ff_snap_ros.nodes.parameters import (dataclass_group, Param,
                                          ParameterTable, per_joint_list,
                                          plant_model_group)

MODEL = plant_model_group('model.', 'the simulated (true) plant')
OPTIONS = dataclass_group('options.', pl.PlantOptions)

#: How commands come in (``command_interface``).
COMMAND_INTERFACES = ('forward_command', 'topic_based')

#: When a command acts in real time (``actuation``).
ACTUATIONS = ('synchronous', 'on_arrival')

#: Topic-based commands: the plugin writes them reliable, volatile, depth 1
#: (``rclcpp::QoS(1)``); a few are kept in case the executor is busy.
HARDWARE_COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.VOLATILE)

#: Topic-based states: the plugin reads them best effort
#: (``rclcpp::SensorDataQoS()``); a reliable, volatile writer serves that
#: reader and a reliable one (``ros2 topic echo``) alike.
HARDWARE_STATE_QOS = HARDWARE_COMMAND_QOS

PARAMETERS = ParameterTable(
    TIMING, FINE,
    Param('mode', 'realtime', "'realtime' (a timer at ts on the ROS clock, "
          "as a robot runs) or 'lockstep' (owns /clock; waits for u[k] "
          'before it steps: deterministic, faster than real time).'),
    Param('input_timeout', 1.0, 'Lockstep: u[k] not here this long [s, '
          'wall] after y[k] is warned as awaited and shown on /diagnostics; '
          'the plant waits on, up to lockstep_wait_limit, then holds the '
          'last input (0: no report and no limit, it waits for ever).',
          low=0.0, high=3600.0),
    WAIT_LIMIT,
    Param('samples', 0, 'Run length [samples] (0: forever).', low=0,
          high=2 ** 31 - 1),
    Param('autostart', True, 'Start when effort_command has a publisher '
          "matched to the plant's reader and joint_states at least "
          'autostart_readers matched readers, '
          'once no new one has matched for 1 s.'),
    Param('autostart_readers', 1, 'Readers of joint_states autostart waits'
          ' for (the loop has 3: trajectory, feedback, logger).', low=1,
          high=1000),
    Param('command_transient_local', False, 'Subscribe to effort_command '
          'with transient-local durability.  Off by default: a restarted '
          'plant would take the writer\'s history (stale commands) as its '
          'first inputs; the bringup starts the plant only once matched.'),
    Param('command_interface', 'forward_command', "How commands come in: "
          "'forward_command' (Float64MultiArray on effort_command, as "
          "ros2_control's forward command controllers send it) or "
          "'topic_based' (JointState on joint_commands_topic, states on "
          "joint_states_topic, as ros2_control's "
          "joint_state_topic_hardware_interface sends and reads them; needs "
          "mode:=realtime)."),
    Param('joint_commands_topic', '/robot_joint_commands', 'topic_based: '
          'the commands topic (the plugin\'s hardware parameter of this '
          'name, with its default).'),
    Param('joint_states_topic', '/robot_joint_states', 'topic_based: the '
          'states topic (the plugin\'s hardware parameter of this name, '
          'with its default).'),
    Param('state_interfaces', ['position', 'velocity', 'effort'],
          'topic_based: the JointState fields published, each with one '
          'value per joint; exactly the state_interface entries of the '
          'joints in the URDF '
          '(the plugin fails on a field whose interface is missing). '
          "position = y[k] as measured, velocity = y'(k Ts), effort = the "
          'input held at k Ts.'),
    Param('max_effort', 1e3, 'Largest plausible |command| [N]: a command '
          'beyond it is rejected (the last valid input is kept), counted '
          'and logged; options.saturation is the actuator limit.', low=0.0,
          high=1e12),
    ACTUATION_DELAY,
    Param('actuation', 'synchronous', "Real time: 'synchronous' (u[k] acts"
          ' on exactly [k Ts + D, (k+1) Ts + D), D = actuation_delay, as a '
          'drive with synchronous outputs; a command that arrives after '
          'its instant is late: counted, the previous input held, and it '
          "acts from the next instant unless the one due there arrived) or "
          "'on_arrival' (each command acts from the instant it arrives: "
          'the delay varies from sample to sample).  Lockstep and '
          'topic_based commands always act as said there.'),
    MODEL,
    per_joint_list('mass_scale', 1.0, 'Per-joint mass factor (mismatch).',
                   1e-6, 1e6),
    per_joint_list('frequency_scale', 1.0, 'Per-joint factor on every mode '
                   'frequency (mismatch).', 1e-6, 1e6),
    per_joint_list('initial_position', 0.0, 'Per-joint initial position '
                   '(at rest) [unit].', -1e9, 1e9),
    OPTIONS,
)


def plants_from(values):
    """Per-joint simulators from the node's parameter values (or raise)."""
    return pl.joint_plants(
        MODEL.build(values), len(values['joints']), values['ts'],
        values['substeps'], OPTIONS.build(values), values['mass_scale'],
        values['frequency_scale'], values['initial_position'],
        values['actuation_delay'])


class PlantSimulatorNode(LoopNode):
    """Plant simulator; see the module docstring."""

    NAME = 'plant_simulator_node'
    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = self.params
        self.mode = p['mode']
        if self.mode not in ENGINES:
            raise ConfigurationError('mode must be one of %s, got %r'
                                     % (sorted(ENGINES), self.mode))
        self.command_interface = p['command_interface']
        if self.command_interface not in COMMAND_INTERFACES:
            raise ConfigurationError('command_interface must be one of %s, '
                                     'got %r' % (list(COMMAND_INTERFACES),
                                                 self.command_interface))
        if p['actuation'] not in ACTUATIONS:
            raise ConfigurationError('actuation must be one of %s, got %r'
                                     % (list(ACTUATIONS), p['actuation']))
        if self.mode == 'realtime' and (p['options.coulomb'] > 0
                                        or p['options.delay']):
            raise ConfigurationError(
                'options.coulomb and options.delay are lockstep options (real'
                ' time propagates the linear model between input changes)')
        self.plants = plants_from(p)
        self.margins = self._check_loop(p)
        self.pub_y = self.create_publisher(JointState, 'joint_states',
                                           DATA_QOS)
        self.pub_fine = self.create_publisher(self.fine_type, 'output_fine',
                                              DATA_QOS)
        self.pub_hw = None
        self.command_sub = None
        if self.command_interface == 'topic_based':
            self._topic_based(p)
        else:
            # A command of the flat layout is read where its values lie;
            # any other bytes take the full path (decoded and validated).
            read = itf.command_reader(len(self.joints))
            self.command_sub = self.create_raw_subscription(
                Float64MultiArray, 'effort_command', self._on_command,
                DATA_QOS if p['command_transient_local'] else INPUT_QOS,
                'command', fast=lambda data: self._on_flat_command(read(data)))
        self.create_service(Trigger, '~/start', self._on_start)
        self.fine_packer = self.fine_packer_for()
        self.steps = 0
        self.run_epoch = self.session    # the epoch of the plant's run
        self.runs = 0                    # runs begun since the start
        self.engine = ENGINES[self.mode](self)
        self.get_logger().info('plant: %d joints, %s, %s'
                               % (len(self.joints), self.mode,
                                  self.plants.sims[0].model))

    def in_real_time(self):
        """Return whether the plant runs on its timer (mode realtime)."""
        return self.params['mode'] == 'realtime'

    def timing(self):
        """Say ts, the mode and D: what the loop's other nodes must fit."""
        return dict(super().timing(), mode=self.params['mode'],
                    actuation_delay=int(round(
                        self.params['actuation_delay'] * 1e9)))

    def _check_loop(self, p):
        """Refuse a D with which the paper's K would not hold this plant."""
        act = self.plants.sims[0].actuation
        if not act.total:
            return None
        model = self.plants.sims[0].model
        b, a = control.design(control.ControllerDesign(mass=model.mass),
                              self.ts)
        m = control.check_delay(model, b, a, self.ts, act.total)
        self.get_logger().info(
            'actuation delay %.6g s: the nominal loop (the paper\'s K for '
            'this plant) has gain margin %.1f dB, phase margin %.1f deg, '
            'modulus margin %.2f' % (act.total, m.gain_margin_db,
                                     m.phase_margin, m.modulus_margin))
        return m

    def _topic_based(self, p):
        """Read JointState commands and publish hardware states."""
        if self.mode != 'realtime':
            raise ConfigurationError(
                "command_interface 'topic_based' needs mode:=realtime "
                '(ros2_control sends commands at its own rate and on its own'
                ' clock: there is no lockstep handshake)')
        fields = list(p['state_interfaces'])
        if not fields or len(set(fields)) != len(fields) or not set(
                fields) <= set(itf.STATE_FIELDS):
            raise ConfigurationError(
                'state_interfaces must be distinct names of %s, got %s'
                % (list(itf.STATE_FIELDS), fields))
        self.state_fields = [f for f in itf.STATE_FIELDS if f in fields]
        self.arrivals = ArrivalStampCheck(p['stamp_window'] * self.ts_ns)
        self.commands_unset = 0
        self._hw_last = None         # (stamp, efforts) last accepted
        try:
            self.pub_hw = self.create_publisher(
                JointState, p['joint_states_topic'], HARDWARE_STATE_QOS)
            self.create_subscription(
                JointState, p['joint_commands_topic'],
                self._on_joint_command, HARDWARE_COMMAND_QOS)
        except NameValidationException as exc:
            raise ConfigurationError(str(exc).splitlines()[0]) from None

    @classmethod
    def endpoints(cls, params):
        """Publish the measurement and the fine grid; read the command."""
        if params['command_interface'] == 'topic_based':
            return (('joint_states', 'output_fine',
                     params['joint_states_topic']),
                    (params['joint_commands_topic'],))
        return ('joint_states', 'output_fine'), ('effort_command',)

    def publish_y(self, k, y):
        """Publish the measurement of sample k."""
        self.pub_y.publish(itf.wire_joint_values(
            self.joints, k, self.ts_ns, y, epoch=self.frame(self.run_epoch)))

    def publish_hardware_state(self, k, position, velocity, effort):
        """Publish the state of sample k for topic-based hardware."""
        values = dict(position=position, velocity=velocity, effort=effort)
        self.pub_hw.publish(itf.pack_hardware_state(
            self.joints, k, self.ts_ns,
            {f: values[f] for f in self.state_fields}))

    def publish_fine(self, k, values):
        """Publish the true output on the fine grid of period k, (N, J)."""
        for msg in self.fine_packer.add(k, values,
                                        self.frame(self.run_epoch)):
            self.pub_fine.publish(msg)

    def flush_fine(self):
        """Publish the periods still waiting for a full batch."""
        for msg in self.fine_packer.flush():
            self.pub_fine.publish(msg)

    def begin_run(self):
        """
        Tag what the plant publishes from now on with a new epoch.

        Called whenever the plant has returned to its initial state: the
        old run's fine grids still waiting go out first, with its epoch.
        """
        self.flush_fine()
        self.run_epoch = itf.fresh_epoch()
        self.runs += 1

    def on_shutdown(self):
        """Publish the fine grids still waiting for a full batch."""
        self.flush_fine()

    def _on_start(self, request, response):
        response.success, response.message = self.engine.start()
        return response

    def on_reset(self):
        """Stop any run and return the plant to its initial state."""
        return self.engine.reset()

    def diagnostic_values(self):
        """Return the engine's counters and the run (its epoch)."""
        out = self.engine.diagnostic_values()
        out.update(runs=self.runs, epoch=self.run_epoch)
        if self.pub_hw is not None:
            out['commands_unset'] = self.commands_unset
        return out

    def _on_flat_command(self, values):
        """Take a command read on the fast path; False: take the full one."""
        if values is None:
            return False
        self._take_command(values)
        return True

    def _on_command(self, msg):
        try:
            u = itf.unpack_command(msg, len(self.joints))
        except itf.InterfaceError as exc:
            self.reject('command', '%s; keeping the last valid input' % exc)
            return
        self._take_command(u)

    def _take_command(self, u):
        if not self.within('command', u, 'max_effort'):
            return                   # the last valid input is kept
        self.engine.command(u)

    def _on_joint_command(self, msg):
        """Take a command of topic-based hardware (the module docstring)."""
        now = now_ns(self)
        keep = '; keeping the last valid input'
        try:
            stamp, u = itf.unpack_joint_command(msg, self.joints)
        except itf.InterfaceError as exc:
            self.reject('command', str(exc) + keep)
            return
        if u is not None and not self.within('command', u, 'max_effort'):
            return
        if u is not None and stamp and self._hw_last is not None and \
                stamp == self._hw_last[0] and (u == self._hw_last[1]).all():
            # The same message again (a replay): it would change nothing
            # but the record of input events.  An equal stamp with new
            # efforts is a newer command on a coarse clock, and is taken.
            self.reject('command', 'repeated command (the stamp and efforts'
                        ' of the last accepted one)' + keep)
            return
        reason = self.arrivals.check(stamp, now)
        if reason is not None:
            self.reject('command', reason + keep)
            return
        if u is None:
            self.commands_unset += 1
            if self.commands_unset == 1:
                self.get_logger().info(
                    'joint commands carry no value yet (every effort NaN: no'
                    ' controller has written the command interfaces); '
                    'holding the last input')
            return
        self._hw_last = (stamp, u)
        self.engine.command(u, now)


#: Autostart: the measurement's readers must have stayed the same this long
#: [s] before the run begins.
AUTOSTART_SETTLE = 1.0


class LockstepEngine:
    """The plant owns /clock and waits for u[k] after publishing y[k]."""

    def __init__(self, node):
        self.node = node
        # Lockstep has no deadline: the y -> u round trip is recorded as
        # the lateness, and only an input timeout counts as a miss.
        node.deadlines = DeadlineMonitor(node.ts, error=math.inf)
        self.timeout = node.params['input_timeout']
        self.samples = node.params['samples']
        self.pub_clock = node.create_publisher(ClockMsg, '/clock', 10)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.u = [0.0] * len(node.joints)     # last valid input
        self.k = 0                   # next sample index
        self.run_start = None
        self.running = False
        self.waiting = False
        self.missed_inputs = 0
        self.wait = LockstepWait(node, 'command')
        node.lockstep_waits.append(self.wait)
        self._timeout_timer = None
        self._rearmed = False        # the timer's period is not timeout
        # y[k] published -> u[k] received [s], for the log and benchmarks.
        self.latencies = collections.deque(maxlen=100000)
        self._t_y = None
        if node.params['autostart']:
            self._auto_readers, self._auto_since = -1, time.monotonic()
            self._auto = node.create_timer(0.1, self._on_autostart,
                                           clock=self.steady)

    def _on_autostart(self):
        node = self.node
        if self.running or node.steps:
            node.destroy_timer(self._auto)
            return
        readers = node.pub_y.get_subscription_count()
        now = time.monotonic()
        if readers != self._auto_readers:
            # Matching goes on: wait until no new reader has come for
            # AUTOSTART_SETTLE, so that no reader misses y[0] (the
            # measurement triggers are volatile).
            self._auto_readers, self._auto_since = readers, now
            return
        # A writer of effort_command matched to our reader, not only on
        # the graph: a command sent before the match is lost (volatile),
        # and the plant would wait input_timeout for each such sample.
        sub = node.command_sub
        if sub is not None and sub.get_publisher_count() > 0 and \
                readers >= node.params['autostart_readers'] and \
                now - self._auto_since >= AUTOSTART_SETTLE:
            node.destroy_timer(self._auto)
            self.begin()

    def start(self):
        """Serve ``~/start``: begin a run; return (success, message)."""
        self.begin()
        return True, 'run started at sample %d; epoch %s' % (
            self.k, self.node.run_epoch)

    def reset(self):
        """Serve ``~/reset``: idle, at rest, a new epoch."""
        self.stop()
        self.node.plants.reset()
        self.u = [0.0] * len(self.node.joints)
        self.node.begin_run()
        return 'plant at rest; next sample %d; epoch %s' % (
            self.k, self.node.run_epoch)

    def begin(self):
        """Reset to the initial state and start a lockstep run (an epoch)."""
        self.stop()
        self.latencies.clear()
        self.node.plants.reset()
        self.u = [0.0] * len(self.node.joints)
        self.node.begin_run()
        self.wait.new_run()
        self.run_start = self.k
        self.running = True
        self._publish_sample()

    def stop(self):
        """End the run (idle): its last fine grids go out."""
        self.running = False
        self.waiting = False
        self._cancel_timeout()
        self.node.flush_fine()

    def _publish_sample(self):
        # Only while a node on sim time listens (the loop's own nodes do
        # not): a publish without a reader costs as much as with one.
        if self.pub_clock.get_subscription_count():
            self.pub_clock.publish(itf.wire_clock(self.k * self.node.ts_ns))
        self.node.publish_y(self.k, self.node.plants.measure())
        self._t_y = time.perf_counter()
        self.waiting = True
        if self.timeout > 0:
            self.wait.begin(self.k)
            self._arm(self.timeout)

    def _arm(self, seconds):
        """Arm the wait's timer: ``seconds`` from now."""
        # One timer for the whole run, re-armed per sample (cheaper than
        # creating one per sample on the hot path); its period is only
        # exchanged when a late command's wait goes on.
        if self._timeout_timer is None:
            self._timeout_timer = self.node.create_timer(
                seconds, self._on_timeout, clock=self.steady)
            return
        if self._rearmed or seconds != self.timeout:
            self._timeout_timer.timer_period_ns = int(round(seconds * 1e9))
            self._rearmed = seconds != self.timeout
        self._timeout_timer.reset()

    def _cancel_timeout(self):
        if self._timeout_timer is not None:
            self._timeout_timer.cancel()
        self.wait.end()

    def _on_timeout(self):
        if not (self.running and self.waiting):
            self._cancel_timeout()
            return
        # No timeout changes a value: the wait goes on (reported) up to
        # lockstep_wait_limit; then the input is given up on, loudly.
        left = self.wait.overdue('held the last input')
        if left is not None:
            self._arm(left)
            return
        self._cancel_timeout()
        self.missed_inputs += 1
        self.node.deadlines.miss()
        self._advance()

    def _advance(self):
        self.waiting = False
        self._cancel_timeout()
        node = self.node
        fine = node.plants.step(self.u)
        node.publish_fine(self.k, fine.T)
        self.k += 1
        node.steps += 1
        if self.samples and self.k - self.run_start >= self.samples:
            self.stop()
            lat = sorted(self.latencies)
            med = lat[len(lat) // 2] * 1e6 if lat else math.nan
            text = 'run complete: %d samples, %d missed inputs, median y ' \
                '-> u round trip %.0f us' % (self.samples, self.missed_inputs,
                                             med)
            if self.wait.failed_in_run:
                node.get_logger().error(
                    '%s; INCOMPLETE: %d command(s) given up on after '
                    'lockstep_wait_limit, the last input held instead'
                    % (text, self.wait.failed_in_run))
            else:
                node.get_logger().info(text)
            return
        self._publish_sample()

    def command(self, u):
        """Take a valid command: it is u[k] if the plant waits for one."""
        self.u = u
        if self.running and self.waiting:
            rtt = time.perf_counter() - self._t_y
            self.latencies.append(rtt)
            # Lockstep: the round trip y[k] published -> u[k] received.
            self.node.deadlines.record(rtt)
            self._advance()

    def diagnostic_values(self):
        """Return the missed inputs and the run's progress."""
        return dict(missed_inputs=self.missed_inputs, running=self.running,
                    next_sample=self.k)


class RealtimeEngine:
    """A timer at Ts; commands act at k Ts + D (or on arrival), exactly."""

    def __init__(self, node):
        self.node = node
        p = node.params
        #: Synchronous: u[k] acts at k Ts + D (commands from effort_command;
        #: ros2_control's topic-based commands act as it writes them).
        self.synchronous = (p['actuation'] == 'synchronous'
                            and node.command_interface != 'topic_based')
        if self.synchronous and not p['actuation_delay'] > 0:
            raise ConfigurationError(
                'actuation_delay must be > 0 with actuation:=synchronous in '
                'real time: u[k] is computed from y[k], so it cannot act at '
                'k Ts itself (or set actuation:=on_arrival)')
        self.plant = RealtimePlant(
            node.plants, actuation_delay=(p['actuation_delay']
                                          if self.synchronous else None))
        # (arrival ns, input) of the recent accepted commands: for
        # diagnostics and for replaying a real-time run offline.
        self.input_events = collections.deque(maxlen=10000)
        # When in its period each input arrives: the delay with which the
        # command of sample k acts (lockstep: 0), which costs tracking.
        self.input_phase = DeadlineMonitor(node.ts)
        # After ~/reset, until the new run's first measurement is out:
        # every command then answers a measurement of the run before.
        self.between_runs = False
        self.commands_before_run = 0
        self.timer = PhaseLockedTimer(node, node.ts_ns, self._tick)

    @property
    def missed_inputs(self):
        """Return the inputs that arrived after the state had moved on."""
        return self.plant.counters.late_inputs

    def start(self):
        """Serve ``~/start``: not in real time."""
        return False, 'start is for lockstep mode'

    def reset(self):
        """Serve ``~/reset``: back to the initial state now, a new epoch."""
        self.node.flush_fine()
        self.plant.reset()
        self.node.begin_run()
        self.between_runs = True
        return 'plant at rest; epoch %s' % self.node.run_epoch

    def command(self, u, now=None):
        """Hold ``u`` from its arrival instant ``now`` [ns, ROS clock]."""
        if self.between_runs:
            self.commands_before_run += 1
            return
        if now is None:
            now = now_ns(self.node)
        if self.synchronous:
            # The command answers the newest measurement out: u[k].
            k = self.plant.k
            try:
                if k is None:
                    raise ValueError('no measurement is out yet')
                self.plant.command(k, now, u)
            except ValueError as exc:
                self.node.reject('command', '%s; keeping the last valid '
                                 'input' % exc)
                return
        else:
            self.plant.input(now, u)
        self.input_events.append((now, u.copy()))
        self.input_phase.record((now % self.node.ts_ns) * 1e-9)

    def _tick(self, k, lateness, skipped):
        node = self.node
        # The instant the timer saw: the plant measures the same sample k.
        got = self.plant.tick(k * node.ts_ns + int(round(lateness * 1e9)))
        node.deadlines.record(lateness)
        node.deadlines.miss(skipped)
        if got is None:
            return                   # jitter: this sample is out already
        k, y = got
        node.steps += 1
        # y[k] first: the loop waits for it; the fine grid is the logger's.
        node.publish_y(k, y)
        self.between_runs = False
        if node.pub_hw is not None:
            _, velocity, effort = self.plant.true_state(k)
            node.publish_hardware_state(k, y, velocity, effort)
        for kk, values in self.plant.completed():
            node.publish_fine(kk, values)

    def diagnostic_values(self):
        """Return the real-time plant's counters and input phases."""
        out = self.plant.counters.as_dict()
        out['commands_before_run'] = self.commands_before_run
        st = self.input_phase.stats()
        out.update(input_phase_p50_ms=st['lateness_p50_ms'],
                   input_phase_p99_ms=st['lateness_p99_ms'])
        return out


ENGINES = {'lockstep': LockstepEngine, 'realtime': RealtimeEngine}


def main(args=None):
    """Run plant_simulator_node."""
    return PlantSimulatorNode.main(args)


if __name__ == '__main__':
    raise SystemExit(main())
