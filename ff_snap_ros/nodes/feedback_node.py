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
feedback_node: the paper's K, ``u[k] = K (r[k] - y[k]) + u_ff[k]``.

Topics (relative, remappable)
    ``joint_states`` (in, JointState): the measurement y[k] (stamp k Ts).
    ``reference`` (in, JointTrajectory): r[k] from trajectory_node.
    ``feedforward_block`` (in, JointTrajectory, the effort block layout):
    u_ff of consecutive samples, from feedforward_node.
    ``effort_command`` (out, Float64MultiArray): u[k], to the plant (or a
    ros2_control effort controller's ``~/commands``): the one message
    per sample.
    ``effort_command_block`` (out, the effort block layout): the same u[k]
    again, ``command_block`` samples a message, for the logger.
    ``effort_command_stamped`` (out, JointState effort; ``stamped_output``,
    off by default): each u[k] with its stamp.

Rule for missing inputs.  y[k] triggers sample k.  If r[k] or u_ff[k] has
not arrived, the node waits (``input_timeout`` > 0; real time runs 0, no
wait).  In real time it waits up to ``input_timeout`` seconds (wall time);
after that it uses ``u_ff[k] = 0`` (counted in ``late_feedforward``); with
r[k] missing it repeats its last command (counted in ``late_reference``).
In lockstep (``max_measurement_age`` 0, or sim time) no wall-clock timeout
may change a value: after ``input_timeout`` the wait is warned and shown
on /diagnostics, and it goes on; only after ``lockstep_wait_limit`` is the
input given up on, loudly (an ERROR, ``wait_failures.inputs``, the run
reported incomplete), and served as in real time
(:class:`.base.LockstepWait`).  It does not wait for an input that can
no longer come: once a later sample's r (or u_ff) has arrived, the stream
has passed sample k (after a ``~/reset``, which clears the buffered inputs
with the controller state, the next ``preview`` samples are served this
way, at once, instead of stalling the loop).  If y[k+1] arrives while
sample k still waits, the plant has moved on (it held its input): sample k
is dropped
(``dropped``), because a command sent now would be taken for k+1.  A
repeated or older measurement, an r[k] or u_ff[k] for a sample already
served, and one already held with the same values are replays: rejected
and counted, never stored.  Nothing raises in a callback.

The plant's runs.  A new epoch on the measurement means the plant is back
at its initial state (it restarted, or was reset by ``~/reset`` or
``~/start``): K starts from rest, the sample waiting is dropped, and so
are the buffered r and u_ff not of the new run; what their writers still
send of the run before (until they follow the plant to its new epoch) is
refused and counted, so that no command of the new run is computed from
the old one's inputs (docs/interfaces.md, "Restarts").
"""

import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import control as ct
from ff_snap_ros.core import paper
from ff_snap_ros.nodes.base import (LockstepWait, LoopNode, now_ns, TIMING,
                                    WAIT_LIMIT)
from ff_snap_ros.nodes.common import DATA_QOS, INPUT_QOS
from ff_snap_ros.nodes.parameters import (dataclass_group, Param,
                                          ParameterTable)
from ff_snap_ros.nodes.peers import Mismatch

CONTROLLER = dataclass_group('controller.', ct.ControllerDesign)

#: The real-time default of ``max_measurement_age``, in periods: a command
#: for a measurement two periods old would act later than K's phase margin
#: allows.
STALE_PERIODS = 2

PARAMETERS = ParameterTable(
    TIMING,
    CONTROLLER,
    Param('use_feedforward', True, 'Add u_ff[k] from feedforward_stamped.'),
    Param('input_timeout', 0.0, 'Wait for a late r[k] or u_ff[k] [s, '
          'wall; 0: no wait, what is held is used at once].  Real time: '
          'then u_ff = 0 (or, r[k] missing, the last command).  Lockstep: '
          'then the wait is reported and goes on, up to '
          "lockstep_wait_limit; keep that below the plant's.", low=0.0,
          high=3600.0),
    WAIT_LIMIT,
    Param('max_measurement_age', lambda v: STALE_PERIODS * v['ts'],
          'Real time: a measurement older than this on the ROS clock when '
          'it is taken (now - k Ts) is not served, its command would act '
          'later than K\'s phase margin allows; counted as stale and missed '
          '[s, 0: off, as a lockstep loop needs: its stamps are the '
          "simulated clock's].", kind=float, low=0.0, high=3600.0,
          default_text='%d ts' % STALE_PERIODS),
    Param('command_block', paper.PREVIEW, 'Commands per '
          'effort_command_block message (the logger\'s copy of u); a '
          'shorter block goes out when no sample has come for a period '
          '[samples].', low=1, high=1000),
    Param('stamped_output', False, 'Also publish each u[k] as its own '
          'JointState on effort_command_stamped (for outside readers; the '
          'logger reads effort_command_block).'),
    Param('max_effort', 1e3, 'Command limit |u| [N]: u is clamped to it '
          '(counted), and a u_ff beyond it is rejected.', low=0.0,
          high=1e12),
    Param('position_limit', 1e6, 'Largest plausible |y| and |r| [unit]: a '
          'measurement or reference beyond it is rejected before it can '
          'reach the controller state.', low=0.0, high=1e15),
    Param('derivative_limit', 1e15, "Largest plausible |r'| ... |r''''| of"
          ' a reference [unit/s^n]: a reference beyond it is rejected (1e15 '
          'is the largest bound trajectory_node plans with).', low=0.0,
          high=1e18),
)


class FeedbackNode(LoopNode):
    """Discrete-time feedback plus feedforward; see the module docstring."""

    NAME = 'feedback_node'
    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.use_ff = self.params['use_feedforward']
        self.timeout = self.params['input_timeout']
        self.spec = CONTROLLER.build(self.params)
        b, a = ct.design(self.spec, self.ts)
        self.controller = ct.Controller(b, a, len(self.joints))
        self.pub = self.create_publisher(Float64MultiArray, 'effort_command',
                                         DATA_QOS)
        self.pub_stamped = self.create_publisher(
            JointState, 'effort_command_stamped', DATA_QOS) \
            if self.params['stamped_output'] else None
        # Volatile: a restarted node acts only on live measurements, never
        # on a transient-local writer's history (r and u_ff are data keyed
        # by sample, so their history is welcome).
        self.create_values_subscription('joint_states',
                                        self._on_measurement, INPUT_QOS,
                                        'measurement')
        self._reference_topic = self.resolve_topic_name('reference')
        self.create_raw_subscription(JointTrajectory, 'reference',
                                     self._on_reference, DATA_QOS,
                                     'reference')
        if self.use_ff:
            self._ff_topic = self.resolve_topic_name('feedforward_block')
            self.create_raw_subscription(JointTrajectory, 'feedforward_block',
                                         self._on_feedforward, DATA_QOS,
                                         'feedforward')
        self.blocks = CommandBlocks(self, self.params['command_block'])
        self._wait_timer = None
        self._lockstep = self.in_lockstep()
        self._wait = LockstepWait(self, 'inputs')
        if self._lockstep:
            self.lockstep_waits.append(self._wait)
        self.r = {}
        self.u_ff = {}
        self.pending = None          # (k, y) waiting for inputs
        self.last_u = np.zeros(len(self.joints))
        self.last_k = None
        self.late_feedforward = 0
        self.late_reference = 0
        self.dropped = 0
        self.measurement_gaps = 0
        self.clamped = 0
        self.non_finite = 0
        self.stale = 0
        self._max_age_ns = int(round(self.params['max_measurement_age']
                                     * 1e9))
        self._started = {'reference': False, 'feedforward': False}
        self.waiting = {'reference': 0, 'feedforward': 0}
        self._t_y = None
        self._epoch = ''                 # the measurement's (the plant's)
        self._data_epoch = {'reference': None, 'feedforward': None}
        self.get_logger().info('K: %s' % (self.spec,))

    @classmethod
    def endpoints(cls, params):
        """Publish the command; read y, r and (optionally) u_ff."""
        subs = ('joint_states', 'reference')
        if params['use_feedforward']:
            subs += ('feedforward_block',)
        pubs = ('effort_command', 'effort_command_block')
        if params['stamped_output']:
            pubs += ('effort_command_stamped',)
        return pubs, subs

    def on_reset(self, keep_inputs=False):
        """Clear the controller state and the buffered inputs."""
        self.controller.reset()
        if not keep_inputs:
            self.r.clear()
            self.u_ff.clear()
        self.pending = None
        self.last_k = None
        self.last_u[:] = 0.0
        self._cancel_wait()
        self.blocks.flush()
        # Until the new run's r and u_ff come, a sample without them waits
        # for its inputs' first message, as at start-up: not a late input.
        self._started = {'reference': bool(self.r),
                         'feedforward': bool(self.u_ff)}
        return 'controller state cleared'

    def in_real_time(self):
        """Return whether measurements age on the wall clock (real time)."""
        return self.params['max_measurement_age'] > 0

    def peer_rules(self, what, timing):
        """Refuse a lockstep plant's stamps with a max_measurement_age."""
        if what == 'measurement' and timing.get('mode') == 'lockstep' and \
                self.params['max_measurement_age'] > 0 and \
                not self.on_sim_time:
            age = self.params['max_measurement_age']
            return [Mismatch(
                'mode', "runs in lockstep (mode 'lockstep': its stamps are "
                "the simulated clock's), this node drops measurements older "
                'than max_measurement_age %g s on the wall clock (real '
                'time): set max_measurement_age:=0 here, or mode:=realtime '
                'there' % age)]
        return []

    def _on_reference(self, msg):
        if not self.peer_ok('reference', self._reference_topic, msg):
            return
        try:
            k0, states = itf.unpack_reference(msg, self.joints, self.ts_ns)
        except itf.InterfaceError as exc:
            self.reject('reference', exc)
            return
        if not self._data(itf.epoch_of(msg), 'reference', self.r):
            return
        if not self.plausible('reference', k0, states.shape[0]):
            return
        if not self.within('reference', states[:, :, 0], 'position_limit') \
                or not self.within('reference', states[:, :, 1:],
                                   'derivative_limit'):
            return
        # Samples already served, or already held with these values, are
        # a replay: counted, never stored (a newer r for a sample still
        # waiting, as after trajectory_node's ~/reset, replaces it).
        new = [p for p in range(states.shape[0])
               if (self.last_k is None or k0 + p > self.last_k)
               and not np.array_equal(self.r.get(k0 + p), states[p, :, 0])]
        if not new:
            self.reject('reference', 'repeated or old samples %d..%d '
                        '(served up to %s): ignored'
                        % (k0, k0 + states.shape[0] - 1, self.last_k))
            return
        self._started['reference'] = True
        for p in new:
            self.r[k0 + p] = states[p, :, 0].copy()
        self._trim(self.r)
        self._try()

    def _on_feedforward(self, msg):
        if not self.peer_ok('feedforward', self._ff_topic, msg):
            return
        try:
            k0, u = itf.unpack_effort_block(msg, self.joints, self.ts_ns,
                                            self.params['stamp_window'])
        except itf.InterfaceError as exc:
            self.reject('feedforward', exc)
            return
        if not self._data(itf.epoch_of(msg), 'feedforward', self.u_ff):
            return
        if not self.plausible('feedforward', k0, len(u)):
            return
        if not self.within('feedforward', u, 'max_effort'):
            return
        new = [p for p in range(len(u))
               if (self.last_k is None or k0 + p > self.last_k)
               and not np.array_equal(self.u_ff.get(k0 + p), u[p])]
        if not new:
            self.reject('feedforward', 'repeated or old samples %d..%d '
                        '(served up to %s): ignored'
                        % (k0, k0 + len(u) - 1, self.last_k))
            return
        self._started['feedforward'] = True
        for p in new:
            self.u_ff[k0 + p] = u[p]
        self._trim(self.u_ff)
        self._try()

    def _on_measurement(self, k, y, epoch, msg):
        if self.new_epoch_id('measurement', epoch):
            # The plant restarted or was reset: a new run.  K starts from
            # rest; inputs not of the new run are dropped (the old run's,
            # or a timer-mode writer's own epoch), the new run's are kept,
            # and the rest of the old streams is refused.
            self.on_reset(keep_inputs=True)
            for what, buf in (('reference', self.r),
                              ('feedforward', self.u_ff)):
                if self._data_epoch[what] != epoch:
                    buf.clear()
                    self._started[what] = False  # the new run's, waited for
            self.plant_began_run(epoch, ('reference', 'feedforward'))
            self._wait.new_run()
        self.plant_sample()
        self._epoch = epoch
        if not self.plausible('measurement', k):
            return
        if not self.within('measurement', y, 'position_limit'):
            return
        if self.last_k is not None and k <= self.last_k:
            self.reject('measurement', 'repeated or old sample %d (at %d): '
                        'ignored' % (k, self.last_k))
            return
        if self._max_age_ns and self._stale(k):
            return
        if self.last_k is not None and k > self.last_k + 1 \
                and self.pending is None:
            # Samples whose measurement never came: nothing was sent.
            self.measurement_gaps += k - self.last_k - 1
            self.deadlines.miss(k - self.last_k - 1)
        self._t_y = time.perf_counter()
        if self.pending is not None:
            # The plant has moved on without u[pending]: a command sent now
            # would be taken for the newer sample, so drop it.
            self.dropped += 1
            self.deadlines.miss()
            self.warn_throttled('dropped', lambda: (
                'sample %d overtaken by %d before its inputs arrived: '
                'dropped (%d so far)' % (self.pending[0], k, self.dropped)))
            self._cancel_wait()
        self.pending = (k, y)
        if not self._try():
            self._arm_wait()

    def _stale(self, k):
        """
        Real time: skip y[k] if it is older than ``max_measurement_age``.

        A node that fell behind (a queue of measurements after a stall)
        would otherwise answer samples long gone, each command acting
        periods late: a loop delay K was not designed for.  The sample is
        counted (stale, missed), a sample still waiting is dropped, and
        the node serves the next fresh one.
        """
        age = now_ns(self) - k * self.ts_ns
        if age <= self._max_age_ns:
            return False
        self.stale += 1
        self.deadlines.miss()
        if self.pending is not None:
            self.dropped += 1
            self._cancel_wait()
            self.pending = None
        self.last_k = k
        self.warn_throttled('stale', lambda: (
            'measurement %d is %.1f ms old (max_measurement_age %.1f ms): '
            'not served; %d stale so far' % (k, age * 1e-6,
                                             self._max_age_ns * 1e-6,
                                             self.stale)))
        return True

    def _data(self, epoch, what, buf):
        """
        Follow an input's epoch; return False to refuse the message.

        Refused: the rest of the plant's previous run.  The buffer is
        dropped when the input's writer starts a new epoch.
        """
        if self.of_previous_run_id(what, epoch):
            return False
        if self.new_epoch_id(what, epoch):
            buf.clear()
        self._data_epoch[what] = epoch
        return True

    @staticmethod
    def _trim(buf, keep=2000):
        while len(buf) > keep:
            buf.pop(min(buf))

    def _ready(self, k):
        return k in self.r and (not self.use_ff or k in self.u_ff)

    def _lost(self, k):
        """
        Return whether an input of sample k can no longer arrive.

        Each input is one in-order reliable stream: once a later sample's
        r (or u_ff) is here, r[k] (u_ff[k]) will never come (after a
        reset, or a writer restarted past it), so waiting would only stall
        the loop.
        """
        if k not in self.r and self.r and max(self.r) > k:
            return True
        return self.use_ff and k not in self.u_ff and bool(self.u_ff) \
            and max(self.u_ff) > k

    def _try(self):
        if self.pending is None:
            return False
        k = self.pending[0]
        if self._ready(k) or self.timeout <= 0.0 or self._lost(k):
            self._finish()
            return True
        return False

    def _arm_wait(self):
        self._cancel_wait()
        self._wait.begin(self.pending[0])
        self._set_timer(self.timeout)

    def _set_timer(self, seconds):
        if self._wait_timer is None:
            self._wait_timer = self.create_timer(
                seconds, self._on_wait_timeout, clock=self._steady)
        else:
            self._wait_timer.timer_period_ns = int(seconds * 1e9)
            self._wait_timer.reset()

    def _cancel_wait(self):
        if self._wait_timer is not None:
            self.destroy_timer(self._wait_timer)
            self._wait_timer = None
        self._wait.end()

    def _on_wait_timeout(self):
        if self.pending is not None and self._lockstep:
            # Lockstep: wait on (reported) until the limit, never replace.
            left = self._wait.overdue('served as in real time')
            if left is not None:
                self._set_timer(left)
                return
        self._cancel_wait()
        if self.pending is not None:
            self._finish()

    def _finish(self):
        k, y = self.pending
        self.pending = None
        self._cancel_wait()
        r = self.r.get(k)
        if r is None:
            self._missing('reference', k, 'repeated the last command')
            u = self.last_u
        else:
            uff = np.zeros(len(self.joints))
            if self.use_ff:
                got = self.u_ff.get(k)
                if got is None:
                    self._missing('feedforward', k,
                                  'feedback only for this sample')
                else:
                    uff = got
            u = self.controller.step(r - y) + uff
            if not np.isfinite(u).all():
                self.non_finite += 1
                self.warn_throttled('non_finite', lambda: (
                    'non-finite command at %d: held the last one (%d so far)'
                    % (k, self.non_finite)), level='error')
                u = self.last_u
            lim = self.params['max_effort']
            if np.abs(u).max() > lim:
                self.clamped += 1
                self.warn_throttled('clamped', lambda: (
                    'u[%d] clamped to max_effort %g (%d so far)'
                    % (k, lim, self.clamped)))
                u = np.clip(u, -lim, lim)
        self.last_u = np.array(u, dtype=float)
        self.last_k = k
        for buf in (self.r, self.u_ff):
            for old in [kk for kk in buf if kk <= k]:
                del buf[old]
        self.pub.publish(itf.wire_command(self.last_u))
        frame = self.frame(self._epoch)
        if self.pub_stamped is not None:
            self.pub_stamped.publish(itf.wire_joint_values(
                self.joints, k, self.ts_ns, self.last_u, field='effort',
                epoch=frame))
        self.blocks.add(k, self.last_u, frame)
        # The response time from y[k]'s arrival to u[k] sent.
        self.deadlines.record(time.perf_counter() - self._t_y)

    def _missing(self, what, k, action):
        """
        Count a missing input of sample k; warn once it has streamed.

        Before the first message of that input (the loop is starting, the
        other node is not up yet; or after ``~/reset``, before the new
        run's first message) it is not a fault: the node says once, at
        INFO, that it waits, and counts the samples as ``waiting``.  Once
        the input has streamed, each miss is counted as late and warned
        (throttled).
        """
        if not self._started[what]:
            self.waiting[what] += 1
            if self.waiting[what] == 1:
                self.get_logger().info('waiting for the first %s message '
                                       '(%s meanwhile)' % (what, action))
            return
        if what == 'reference':
            self.late_reference += 1
            count = self.late_reference
        else:
            self.late_feedforward += 1
            count = self.late_feedforward
        self.warn_throttled('late_' + what, lambda: (
            '%s of sample %d missing: %s (%d so far)'
            % (what, k, action, count)))

    def diagnostic_values(self):
        """Return the late inputs, dropped samples and measurement gaps."""
        return dict(late_feedforward=self.late_feedforward,
                    late_reference=self.late_reference,
                    waiting_reference=self.waiting['reference'],
                    waiting_feedforward=self.waiting['feedforward'],
                    dropped=self.dropped, clamped=self.clamped,
                    non_finite=self.non_finite,
                    measurement_gaps=self.measurement_gaps,
                    stale=self.stale)


class CommandBlocks:
    """
    The commands sent, again, ``size`` samples a message: the logger's copy.

    A block goes out when it is full, when the next command is not the
    next sample (a reset, a sample dropped), and when no command has
    followed for a period of steady time (the run has stopped, or
    lockstep waits): the logger then has every command sent.
    """

    def __init__(self, node, size):
        self.node = node
        self.size = size
        self.pub = node.create_publisher(
            JointTrajectory, 'effort_command_block', DATA_QOS)
        self.k0 = None
        self.values = np.empty((size, len(node.joints)))
        self.count = 0
        self.frame = ''
        self._timer = node.create_timer(2 * node.ts, self._idle,
                                        clock=node._steady)
        self._timer.cancel()

    def add(self, k, u, frame):
        """Take u[k]; send the block when it is full."""
        if self.count and (k != self.k0 + self.count or frame != self.frame):
            self.flush()
        if not self.count:
            self.k0, self.frame = k, frame
        self.values[self.count] = u
        self.count += 1
        if self.count == self.size:
            self.flush()
        else:
            self._timer.reset()

    def _idle(self):
        self._timer.cancel()
        self.flush()

    def flush(self):
        """Send the commands held, if any."""
        if self.count:
            self.pub.publish(itf.wire_effort_block(
                self.node.joints, self.k0, self.node.ts_ns,
                self.values[:self.count], self.frame))
            self.count = 0


def main(args=None):
    """Run feedback_node."""
    return FeedbackNode.main(args)


if __name__ == '__main__':
    raise SystemExit(main())
