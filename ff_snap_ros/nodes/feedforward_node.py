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
    ``feedforward_stamped`` (out, JointState effort, stamp k Ts): published
    as soon as ``u_ff[k]`` is defined (``preview`` samples after the
    reference sample k arrives); what feedback_node consumes.
    ``feedforward`` (out, Float64MultiArray, joint order): published by a
    timer at every control sample k of the ROS clock, carrying
    ``u_ff[k]``; remap it to ``/effort_controller/commands`` to drive a
    ros2_control effort controller directly (``timed_output``; the lockstep
    bringup turns it off, as its feedback consumes the stamped topic).
    The timer is not phase-locked to the k Ts grid: u_ff[k] leaves at the
    first tick inside [k Ts, (k+1) Ts), up to one period late, and a second
    tick in the same interval (jitter) resends it.  Where sample-accurate
    timing matters, consume ``feedforward_stamped``.

Computation.  :class:`ff_snap_ros.core.feedforward.FeedforwardStream`: the
lifted differentiator coefficients are computed once at start-up; a
reference sample costs a few small products.

Live tuning.  ``theta`` (flat, joint-major, J x B) may be set at run time.
A change is validated (length, finiteness) and rejected with a reason if
bad; an accepted one takes effect at the next super-frame boundary (the
least common multiple of the mr frame lengths: 4 for the default basis), so
no mr frame mixes two thetas.

Late input.  When the timer finds ``u_ff[k]`` undefined (its reference has
not arrived), the node publishes zeros for that sample (feedback only),
counts it in ``late``, and warns at most once a second.  A reference that
skips samples restarts the stream at the new sample (counted in ``gaps``).
"""

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ff_snap_ros import interfaces as itf
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core.plant import ModalModel
from ff_snap_ros.nodes.common import (add_matched_service, DATA_QOS, declare,
                                      declare_timing, ParameterError, reject,
                                      result, run, value)


class FeedforwardNode(Node):
    """Streaming feedforward; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('feedforward_node', **kwargs)
        declare_timing(self)
        self.differentiator = declare(
            self, 'differentiator', 'mr', "'mr' (multirate ZOH), 'bd' "
            "(backward) or 'sampled' (analytic derivatives at k Ts).",
            read_only=True)
        self.orders = declare(self, 'orders', [1, 2, 4],
                              'Basis derivative orders (1 velocity, 2 '
                              'acceleration, 3 jerk, 4 snap).',
                              read_only=True)
        self.sampled_velocity = declare(
            self, 'sampled_velocity', True, "Order 1 is the sampled r'(k Ts)"
            ' (the paper), not a differentiator output.', read_only=True)
        self.timed = declare(
            self, 'timed_output', True, 'Publish feedforward (Float64Multi'
            'Array) by a timer at each sample of the ROS clock.',
            read_only=True)
        declare(self, 'theta', [], 'theta, flat joint-major (J x B); empty: '
                'physical theta of the model parameters below.',
                array_type=float)
        m = ModalModel()
        declare(self, 'model.m', m.m, 'Mass for physical theta [kg].',
                read_only=True)
        declare(self, 'model.k', list(m.k), 'Mode gains.', read_only=True)
        declare(self, 'model.zeta', list(m.zeta), 'Mode damping.',
                read_only=True)
        declare(self, 'model.omega', list(m.omega),
                'Mode frequencies [rad/s].', read_only=True)
        declare(self, 'model.viscous', 0.0, 'Viscous friction [N s/m].',
                read_only=True)
        try:
            self.orders = ffm.check_orders(self.orders)
            theta = value(self, 'theta')
            if len(theta) == 0:
                model = ModalModel(
                    m=self.get_parameter('model.m').value,
                    k=tuple(self.get_parameter('model.k').value),
                    zeta=tuple(self.get_parameter('model.zeta').value),
                    omega=tuple(self.get_parameter('model.omega').value),
                    viscous=self.get_parameter('model.viscous').value)
                theta = np.tile(ffm.physical_theta(model, self.orders),
                                len(self.joints))
            self.theta = ffm.check_theta(theta, len(self.joints),
                                         len(self.orders))
            self.stream = self._new_stream()
            if self.stream.width > itf.STATE_WIDTH:
                raise ValueError(
                    'orders %s with %s need %d reference derivatives; the '
                    'reference carries %d (r ... r\'\'\'\')'
                    % (list(self.orders), self.differentiator,
                       self.stream.width, itf.STATE_WIDTH))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_stamped = self.create_publisher(
            JointState, 'feedforward_stamped', DATA_QOS)
        self.pub = self.create_publisher(Float64MultiArray, 'feedforward',
                                         DATA_QOS)
        self.create_subscription(JointTrajectory, 'reference',
                                 self._on_reference, DATA_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        add_matched_service(self)
        if self.timed:
            self.create_timer(self.ts, self._on_timer)
        self.values = {}             # k -> u_ff[k] (J,), pending for timer
        self._timed_k = None         # last sample the timer published
        self._timed_u = None
        self.late = 0
        self.gaps = 0
        self.rejected = 0
        self.computed = 0
        self.get_logger().info(
            'feedforward: %s, orders %s, preview %d, theta %s'
            % (self.differentiator, list(self.orders), self.stream.preview,
               self.theta.tolist()))

    def _new_stream(self):
        self.start = None            # absolute index of stream sample 0
        self._seen = {}              # recent reference states by index
        return ffm.FeedforwardStream(len(self.joints), self.ts, self.theta,
                                     self.orders, self.differentiator,
                                     self.sampled_velocity)

    def _on_set(self, params):
        for p in params:
            if p.name != 'theta':
                continue
            try:
                theta = ffm.check_theta(p.value, len(self.joints),
                                        len(self.orders))
            except ValueError as exc:
                self.get_logger().warn('theta rejected: %s' % exc)
                return result(False, str(exc))
            self.theta = theta
            self.stream.set_theta(theta)
            self.get_logger().info(
                'theta %s accepted; applies from the next frame boundary'
                % theta.tolist())
        return result(True)

    def _on_reset(self, request, response):
        self.stream = self._new_stream()
        self.values.clear()
        response.success = True
        response.message = 'stream reset; theta %s' % self.theta.tolist()
        return response

    def _on_reference(self, msg):
        try:
            k0, states = itf.unpack_reference(msg, self.joints, self.ts_ns)
        except itf.InterfaceError as exc:
            reject(self, 'reference', exc)
            return
        if self.start is None:
            self.start = k0
        expected = self.start + self.stream.received
        skip = expected - k0
        if skip < 0:
            self._restart(k0, 'reference skipped samples %d..%d'
                          % (expected, k0 - 1))
            skip = 0
        elif skip > 0 and any(
                not np.array_equal(self._seen.get(k0 + p), states[p])
                for p in range(min(skip, states.shape[0]))
                if k0 + p in self._seen):
            # Samples we already have, but with other values: a new
            # reference (e.g. trajectory_node was reset alone).
            self._restart(k0, 'reference changed at sample %d' % k0)
            skip = 0
        for p in range(skip, states.shape[0]):
            first, vals = self.stream.push(states[p])
            self._seen[k0 + p] = states[p]
            for c in range(vals.shape[1]):
                self._emit(self.start + first + c, vals[:, c])
        while len(self._seen) > 64:
            self._seen.pop(min(self._seen))

    def _restart(self, k0, why):
        self.gaps += 1
        self.get_logger().error('%s: stream restarted at %d' % (why, k0))
        self.stream = self._new_stream()
        self._seen = {}
        self.start = k0

    def _emit(self, k, u):
        self.computed += 1
        self.values[k] = u.copy()
        if len(self.values) > 1000:
            self.values.pop(min(self.values))
        self.pub_stamped.publish(itf.pack_joint_values(
            self.joints, k, self.ts_ns, u, field='effort'))

    def _on_timer(self):
        k = self.get_clock().now().nanoseconds // self.ts_ns
        for old in [kk for kk in self.values if kk < k]:
            del self.values[old]
        if k == self._timed_k:       # jitter: a second tick in the interval
            self.pub.publish(itf.pack_command(self._timed_u))
            return
        self._timed_k = k
        u = self.values.get(k)
        if u is None:
            u = np.zeros(len(self.joints))
            if self.start is not None:
                self.late += 1
                self.get_logger().warn(
                    'u_ff[%d] not ready (reference late): sent zeros; %d late'
                    ' so far' % (k, self.late), throttle_duration_sec=1.0)
        self._timed_u = u
        self.pub.publish(itf.pack_command(u))


def main(args=None):
    """Run feedforward_node."""
    return run(FeedforwardNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
