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
feedforward_node: ``u_ff[k] = Psi[k] theta`` from the reference stream.

Topics (relative, remappable)
    ``reference`` (in, JointTrajectory): from trajectory_node.
    ``feedforward_block`` (out, JointTrajectory, the effort block layout):
    the u_ff[k] that a reference message defines (``preview`` samples
    after the reference sample k arrives), all in one message, sent as
    soon as they are; what feedback_node and logger_node read.
    ``feedforward_stamped`` (out, JointState effort, stamp k Ts;
    ``stamped_output``, off by default): each u_ff[k] as its own message.
    ``feedforward`` (out, Float64MultiArray, joint order): published by a
    timer at every control sample k of the ROS clock, carrying
    ``u_ff[k]``; remap it to ``/effort_controller/commands`` to drive a
    ros2_control effort controller directly (``timed_output``; the lockstep
    bringup turns it off, as its feedback consumes the stamped topic).
    The timer is phase-locked to the k Ts grid of the ROS clock
    (:class:`ff_snap_ros.nodes.base.PhaseLockedTimer`): u_ff[k] leaves just
    after k Ts; a late tick sends the sample that is due, never a stale
    one, and a second tick for the same sample (jitter) sends nothing.
    Lateness and missed samples are on ``/diagnostics``.
    ``joint_trajectory`` (out, JointTrajectory, ``jtc_output``; off by
    default): for a ros2_control JointTrajectoryController with the effort
    command interface (remap it to
    ``/joint_trajectory_controller/joint_trajectory``).  After every
    reference message that defines new u_ff, the newest ``jtc_window``
    samples whose u_ff is known, as :class:`ff_snap_ros.core.jtc.ZohWindow`
    points: r, r', r'' of sample k with ``effort = u_ff[k]`` at
    ``time_from_start = (k - k_first) Ts`` and again (r, r', r'' of that
    instant) at ``(k - k_first + 1) Ts - jtc_hold_end``, so that JTC's
    linear interpolation of effort keeps u_ff held; ``header.stamp =
    k_first Ts + jtc_stamp_offset``.  Each message starts in the past and
    replaces the previous one in JTC without a step (docs/ros2_control.md).
    A window that has already ended by the node's clock (a backlog of
    reference messages) is not sent, but counted in ``jtc_stale``.
    Reliable, volatile, depth 10: a JTC that starts late gets no stale
    trajectory.

Computation.  :class:`ff_snap_ros.core.feedforward.IndexedFeedforward`: the
lifted differentiator coefficients are computed once at start-up; a
reference sample costs a few small products.  With ``inversion: ptc`` the
stream is instead perfect tracking control of the nominal model given by
the ``model.*`` parameters (:class:`ff_snap_ros.core.ptc.PtcStream`, one
frame of n = model order samples of preview, from the reference samples
alone); there is no basis and no theta then.  Overlapping preview windows,
skipped samples and a changed reference are handled there (see its
docstring); this node only unpacks, pushes and packs.

Live tuning.  ``theta`` (flat, joint-major, J x B; default: the physical
theta of the ``model.*`` parameters) may be set at run time (not with an
``inversion``: it has no theta, and a change is rejected).  A change is
validated (length, finiteness) in the on-set callback and rejected with a
reason if bad; an accepted one is applied in the post-set callback and
takes effect at the next super-frame boundary (the least common multiple
of the mr frame lengths: 4 for the default basis), so no mr frame mixes
two thetas.

Bad input.  A reference beyond ``position_limit`` (|r|) or
``derivative_limit`` (|r'| ... |r''''|) is rejected before it reaches the
stream, as is one that brings no sample not yet received (a replay or a
stale message: it never restarts the stream).  Each is counted under
``rejected.reference``.

Late input.  When the timer finds ``u_ff[k]`` undefined (its reference has
not arrived), the node publishes zeros for that sample (feedback only),
counts it in ``late``, and warns at most once a second.
"""

import time

import numpy as np
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from ff_snap_ros.wire import layouts as itf
from ff_snap_ros.core import differentiators as dif
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import jtc
from ff_snap_ros.core import ptc
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.nodes.base import LoopNode, now_ns, PhaseLockedTimer, TIMING
from ff_snap_ros.nodes.common import DATA_QOS, result
from ff_snap_ros.nodes.parameters import (Param, ParameterTable,
                                          plant_model_group)

MODEL = plant_model_group('model.', 'the physical theta and the '
                          'inversion')

#: joint_trajectory: reliable (as JTC's SystemDefaultsQoS subscription),
#: volatile, so that a controller started late is not handed trajectories
#: that have already ended (JTC refuses them with an error each).
JTC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)


def _physical_theta(values):
    """Return the default theta: the model's physical theta per joint."""
    model = MODEL.build(values)
    orders = ffm.check_orders(values['orders'])
    return np.tile(ffm.physical_theta(model, orders),
                   len(values['joints'])).tolist()


PARAMETERS = ParameterTable(
    TIMING,
    Param('differentiator', 'mr', 'Differentiator of the basis functions: '
          'one of %s.' % ', '.join(
              '%s (%s)' % (d.name, d.label)
              for d in dif.DIFFERENTIATORS.values())),
    Param('inversion', '', 'Model inversion that makes the whole u_ff '
          'from the nominal model.* instead of the basis: empty (none: Psi '
          'theta), or one of %s (ptc: perfect tracking control, the '
          'multirate inversion of the model at ts); with one, '
          'differentiator, orders, sampled_velocity and theta are not used.'
          % ', '.join(sorted(ptc.INVERSIONS))),
    Param('orders', list(ffm.DEFAULT_ORDERS), 'Basis derivative orders (1 '
          'velocity, 2 acceleration, 3 jerk, 4 snap).', low=1, high=8),
    Param('sampled_velocity', True, "Order 1 is the sampled r'(k Ts) (the "
          'paper), not a differentiator output.'),
    Param('timed_output', True, 'Publish feedforward (Float64MultiArray) by'
          ' a timer at each sample of the ROS clock.'),
    Param('stamped_output', False, 'Also publish each u_ff[k] as its own '
          'JointState on feedforward_stamped (for outside readers; the loop '
          'reads feedforward_block).'),
    Param('jtc_output', False, 'Publish the feedforward as '
          'trajectory_msgs/JointTrajectory on joint_trajectory, for a '
          'ros2_control JointTrajectoryController with the effort command '
          'interface (docs/ros2_control.md).'),
    Param('jtc_window', 16, 'Samples per joint_trajectory message (two '
          'points each): the newest ones whose u_ff is known; more than '
          "trajectory_node's preview, so each message starts in the past "
          '[samples].', low=1, high=1000),
    Param('jtc_hold_end', 1e-6, 'The second point of sample k is at (k+1) '
          'Ts - jtc_hold_end, with u_ff[k] again, so JTC holds u_ff (ZOH) '
          'instead of ramping it; less than ts, whole ns [s].',
          low=1e-9, high=10.0),
    Param('jtc_stamp_offset', 0.0, 'Added to the header.stamp of '
          'joint_trajectory; the JTC update period cancels the one-period '
          'lead of an effort-only JTC (it writes the effort sampled one '
          'period ahead); whole ns [s].', low=0.0, high=10.0),
    Param('position_limit', 1e6, 'Largest plausible |r| [unit]: a '
          'reference beyond it is rejected before it reaches the stream.',
          low=0.0, high=1e15),
    Param('derivative_limit', 1e15, "Largest plausible |r'| ... |r''''| of"
          ' a reference [unit/s^n]: a reference beyond it is rejected (1e15 '
          'is the largest bound trajectory_node plans with).', low=0.0,
          high=1e18),
    MODEL,
    Param('theta', _physical_theta, 'theta, flat joint-major (J x B); '
          'default: the physical theta of the model.* parameters.',
          kind=float, array=True, low=-1e12, high=1e12, read_only=False,
          default_text='physical theta of model.*'),
)


class FeedforwardNode(LoopNode):
    """Streaming feedforward; see the module docstring."""

    NAME = 'feedforward_node'
    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._epoch = ''                 # of the reference being served
        p = self.params
        self.differentiator = dif.differentiator(p['differentiator']).name
        self.orders = ffm.check_orders(p['orders'])
        self.timed = p['timed_output']
        self.theta = ffm.check_theta(p['theta'], len(self.joints),
                                     len(self.orders))
        self.inversion = p['inversion'] or None
        self.ff = ffm.IndexedFeedforward(
            len(self.joints), self.ts, self.theta, self.orders,
            self.differentiator, p['sampled_velocity'],
            inversion=self.inversion,
            model=MODEL.build(p) if self.inversion else None)
        if self.ff.width > itf.STATE_WIDTH:
            raise ConfigurationError(
                "orders %s with %s need %d reference derivatives; the "
                "reference carries %d (r ... r'''')"
                % (list(self.orders), self.differentiator, self.ff.width,
                   itf.STATE_WIDTH))
        self._theta_next = None
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.pub_block = self.create_publisher(
            JointTrajectory, 'feedforward_block', DATA_QOS)
        self.pub_stamped = self.create_publisher(
            JointState, 'feedforward_stamped', DATA_QOS) \
            if p['stamped_output'] else None
        self.pub = self.create_publisher(Float64MultiArray, 'feedforward',
                                         DATA_QOS)
        # The reference on the grid where the input acts, k Ts + D.
        self._reference_topic = self.resolve_topic_name(
            'actuation_reference')
        self.create_raw_subscription(JointTrajectory, 'actuation_reference',
                                     self._on_reference, DATA_QOS,
                                     'reference')
        if self.timed:
            self.timer = PhaseLockedTimer(self, self.ts_ns, self._on_tick)
        self._open_jtc_output(p)
        self.values = {}             # k -> u_ff[k] (J,), pending for timer
        self.late = 0
        self.computed = 0
        self._log_configuration(p)

    def _open_jtc_output(self, p):
        """Set up the joint_trajectory output (``jtc_output``), or none."""
        self.jtc = None
        self.jtc_messages = 0
        self.jtc_stale = 0
        if p['jtc_output']:
            try:
                hold_end = itf.period_ns(p['jtc_hold_end'], 'jtc_hold_end')
                if hold_end >= self.ts_ns:
                    raise ValueError('jtc_hold_end must be less than ts '
                                     '(%g s), got %g s'
                                     % (self.ts, p['jtc_hold_end']))
                self.jtc_offset_ns = 0 if p['jtc_stamp_offset'] == 0 else \
                    itf.period_ns(p['jtc_stamp_offset'], 'jtc_stamp_offset')
                self.jtc = jtc.ZohWindow(len(self.joints), self.ts_ns,
                                         p['jtc_window'], hold_end)
            except ValueError as exc:
                raise ConfigurationError(str(exc)) from None
            self.pub_jtc = self.create_publisher(
                JointTrajectory, 'joint_trajectory', JTC_QOS)

    def _log_configuration(self, p):
        """Log what this node computes: the method, preview and theta."""
        if self.inversion:
            self.get_logger().info(
                'feedforward: %s of the nominal %s model, preview %d'
                % (self.inversion, p['model.type'], self.ff.preview))
        else:
            self.get_logger().info(
                'feedforward: %s, orders %s, preview %d, theta %s'
                % (self.differentiator, list(self.orders), self.ff.preview,
                   self.theta.tolist()))

    def in_real_time(self):
        """Return whether u_ff goes out on the timer (timed_output)."""
        return self.params['timed_output']

    @classmethod
    def endpoints(cls, params):
        """Publish u_ff (stamped; timed, JTC if enabled); read r(k Ts + D)."""
        pubs = ('feedforward_block',)
        if params['stamped_output']:
            pubs += ('feedforward_stamped',)
        if params['timed_output']:
            pubs += ('feedforward',)
        if params['jtc_output']:
            pubs += ('joint_trajectory',)
        return pubs, ('actuation_reference',)

    @property
    def gaps(self):
        """Return how often the stream restarted (gap or new reference)."""
        return self.ff.restarts

    @property
    def stream(self):
        """Return the current FeedforwardStream."""
        return self.ff.stream

    def _on_set(self, params):
        """Check a theta change; applied in :meth:`_post_set`."""
        for p in params:
            if p.name != 'theta':
                continue
            if self.inversion:
                reason = '%s has no theta to set' % self.inversion
                self.get_logger().warn('theta rejected: %s' % reason)
                return result(False, reason)
            try:
                # Shape and finiteness, then the table's range (rclpy
                # checks no array elements).
                self._theta_next = ffm.check_theta(
                    p.value, len(self.joints), len(self.orders))
                PARAMETERS.check({'theta': list(p.value)})
            except (ValueError, TypeError) as exc:
                self.get_logger().warn('theta rejected: %s' % exc)
                return result(False, str(exc))
        return result(True)

    def _post_set(self, params):
        """Apply an accepted theta from the next frame boundary."""
        if any(p.name == 'theta' for p in params) and \
                self._theta_next is not None:
            self.theta = self._theta_next
            self._theta_next = None
            self.ff.set_theta(self.theta)
            self.get_logger().info(
                'theta %s accepted; applies from the next frame boundary'
                % self.theta.tolist())

    def on_reset(self):
        """Restart the stream at the next reference sample."""
        self.ff.reset()
        self.values.clear()
        if self.jtc is not None:
            self.jtc.reset()
        return 'stream reset; theta %s' % self.theta.tolist()

    def _on_reference(self, msg):
        if not self.peer_ok('reference', self._reference_topic, msg):
            return
        try:
            k0, states = itf.unpack_reference(msg, self.joints, self.ts_ns)
        except itf.InterfaceError as exc:
            self.reject('reference', exc)
            return
        if self.new_epoch('reference', msg):
            self.on_reset()                   # trajectory_node restarted
        self._epoch = itf.epoch_of(msg)
        if not self.plausible('reference', k0, states.shape[0]):
            return
        if not self.within('reference', states[:, :, 0], 'position_limit') \
                or not self.within('reference', states[:, :, 1:],
                                   'derivative_limit'):
            return
        ff = self.ff
        if ff.start is not None and \
                k0 + states.shape[0] <= ff.start + ff.stream.received:
            # Nothing new: a replay, or a stale message; never a restart
            # (a new reference always brings samples not yet received).
            self.reject('reference', 'repeated or old samples %d..%d '
                        '(received up to %d): ignored'
                        % (k0, k0 + states.shape[0] - 1,
                           ff.start + ff.stream.received - 1))
            return
        t0 = time.perf_counter()
        emitted, restart = self.ff.push(k0, states)
        if restart is not None:
            self.get_logger().error(
                'reference %s at sample %d: stream restarted there'
                % ('skipped samples' if restart == 'gap' else 'changed', k0))
        if self.jtc is not None:
            if restart is not None:
                self.jtc.forget_from(k0)
            self.jtc.add_reference(k0, states)
        for k, u in emitted:
            self._emit(k, u)
        for k0, block in itf.consecutive(emitted):
            self.pub_block.publish(itf.wire_effort_block(
                self.joints, k0, self.ts_ns, block, self.frame(self._epoch)))
        if self.jtc is not None and emitted:
            self._publish_trajectory()
        if not self.timed:
            # Without the timed output: the response time per reference.
            self.deadlines.record(time.perf_counter() - t0)

    def _emit(self, k, u):
        self.computed += 1
        self.values[k] = u
        if self.jtc is not None:
            self.jtc.add_feedforward(k, u)
        if len(self.values) > 1000:
            self.values.pop(min(self.values))
        if self.pub_stamped is not None:
            self.pub_stamped.publish(itf.wire_joint_values(
                self.joints, k, self.ts_ns, u, field='effort',
                epoch=self.frame(self._epoch)))

    def _publish_trajectory(self):
        """Publish the newest window on joint_trajectory (jtc_output)."""
        got = self.jtc.take()
        if got is None:
            return
        k_first, traj = got
        stamp = k_first * self.ts_ns + self.jtc_offset_ns
        now = now_ns(self)
        if stamp + int(traj.times_ns[-1]) < now:
            # Ended already (a backlog of reference messages, e.g. the
            # transient-local history at start): JTC would refuse it.
            self.jtc_stale += 1
            self.warn_throttled('jtc_stale', lambda: (
                'joint_trajectory: window of samples %d..%d has ended; not '
                'sent (%d so far)' % (k_first, k_first + len(traj) // 2 - 1,
                                      self.jtc_stale)), level='info')
            return
        self.pub_jtc.publish(itf.pack_controller_trajectory(
            self.joints, stamp, traj.times_ns, traj.positions,
            traj.velocities, traj.accelerations, traj.effort))
        self.jtc_messages += 1

    def _on_tick(self, k, lateness, skipped):
        """Publish u_ff[k] just after k Ts (the timed, phase-locked output)."""
        self.deadlines.record(lateness)
        self.deadlines.miss(skipped)
        for old in [kk for kk in self.values if kk < k]:
            del self.values[old]
        u = self.values.get(k)
        if u is None:
            u = np.zeros(len(self.joints))
            if self.ff.start is not None:
                self.late += 1
                self.deadlines.miss()
                self.warn_throttled('late', lambda: (
                    'u_ff[%d] not ready (reference late): sent zeros; %d late'
                    ' so far' % (k, self.late)))
        self.pub.publish(itf.wire_command(u))

    def diagnostic_values(self):
        """Return restarts, late timed samples, computed samples (, JTC)."""
        out = dict(restarts=self.ff.restarts, late=self.late,
                   computed=self.computed)
        if self.jtc is not None:
            out['jtc_messages'] = self.jtc_messages
            out['jtc_stale'] = self.jtc_stale
        return out


def main(args=None):
    """Run feedforward_node."""
    return FeedforwardNode.main(args)


if __name__ == '__main__':
    raise SystemExit(main())
