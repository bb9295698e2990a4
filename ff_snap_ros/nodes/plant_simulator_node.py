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
    ``output_fine`` (out, JointTrajectory): the true y(t) on the fine grid
    of each period, for the logger.
    ``/clock`` (out, rosgraph_msgs/Clock): in lockstep mode only.

Lockstep mode (default).  The simulator owns time.  For each sample k it
publishes ``/clock = k Ts`` and y[k], then waits for the command.  The
first valid command received after y[k] is u[k]; the plant integrates
[k Ts, (k+1) Ts) exactly, publishes the fine grid of that period and moves
on.  If no command arrives within ``input_timeout`` seconds (wall time),
it holds the last input, counts the event in ``missed_inputs``, warns, and
moves on: never a hang, never a crash (``input_timeout:=0`` waits forever,
for debugging).  A run starts with ``~/start`` (or,
with ``autostart``, once ``effort_command`` has a publisher and
``joint_states`` a subscriber) and
lasts ``samples`` samples (0: forever).  ``~/reset`` stops the run and
returns the plant to its initial state; sample indices keep counting, so
the clock never runs backwards.

Real-time mode.  A wall-clock timer at Ts publishes y[k] and the fine grid
of the period before; an input is held from the instant it arrives, and the
state is propagated exactly (matrix exponential) between input changes.
Only this 5 ms loop rides on a ROS timer; the fine grid does not.  Coulomb
friction and the one-sample delay are lockstep options and are refused in
real time.
"""

import collections
import math
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ff_snap_ros import interfaces as itf
from ff_snap_ros.core import plant as pl
from ff_snap_ros.nodes.common import (add_matched_service, DATA_QOS, declare,
                                      declare_timing, INPUT_QOS,
                                      ParameterError, reject, run, value)


def plants_from(values, joints, ts, substeps):
    """Per-joint simulators from a dict of parameter values (or raise)."""
    base = pl.ModalModel(m=values['model.m'], k=tuple(values['model.k']),
                         zeta=tuple(values['model.zeta']),
                         omega=tuple(values['model.omega']),
                         viscous=values['model.viscous'],
                         allow_any_gain=values['model.allow_any_gain'])
    opts = pl.PlantOptions(
        coulomb=values['options.coulomb'],
        saturation=(values['options.saturation']
                    if values['options.saturation'] > 0 else math.inf),
        quantization=values['options.quantization'],
        noise_std=values['options.noise_std'],
        seed=values['options.seed'], delay=values['options.delay'])
    return pl.joint_plants(base, joints, ts, substeps, opts,
                           values['mass_scale'], values['frequency_scale'],
                           values['initial_position'])


PARAMS = ('model.m', 'model.k', 'model.zeta', 'model.omega', 'model.viscous',
          'model.allow_any_gain', 'mass_scale', 'frequency_scale',
          'initial_position', 'options.coulomb', 'options.saturation',
          'options.quantization', 'options.noise_std', 'options.seed',
          'options.delay')


class PlantSimulatorNode(Node):
    """Plant simulator; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('plant_simulator_node', **kwargs)
        declare_timing(self, fine=True)
        self.mode = declare(self, 'mode', 'lockstep',
                            "'lockstep' (owns /clock) or 'realtime'.",
                            read_only=True)
        self.timeout = declare(self, 'input_timeout', 1.0,
                               'Lockstep: wait for u[k] this long [s, wall]'
                               ', then hold the last input (0: wait '
                               'forever).', read_only=True, low=0.0,
                               high=3600.0)
        self.samples = declare(self, 'samples', 0,
                               'Run length [samples] (0: forever).',
                               read_only=True, low=0)
        self.autostart = declare(self, 'autostart', True,
                                 'Start when effort_command has a publisher '
                                 'and joint_states a subscriber.',
                                 read_only=True)
        self.command_latched = declare(
            self, 'command_transient_local', False, 'Subscribe to '
            'effort_command with transient-local durability (lockstep with '
            'feedback_node: no command lost at start; needs a transient-local'
            ' publisher).', read_only=True)
        m = pl.ModalModel()
        ro = dict(read_only=True)
        declare(self, 'model.m', m.m, 'Mass [kg].', **ro)
        declare(self, 'model.k', list(m.k), 'Mode gains (+-1).', **ro)
        declare(self, 'model.zeta', list(m.zeta), 'Mode damping [-].', **ro)
        declare(self, 'model.omega', list(m.omega), 'Mode frequencies '
                '[rad/s].', **ro)
        declare(self, 'model.viscous', 0.0, 'Viscous friction [N s/m].',
                **ro)
        declare(self, 'model.allow_any_gain', False, 'Accept mode gains '
                'other than +-1.', **ro)
        declare(self, 'mass_scale', [], 'Per-joint mass factor (mismatch; '
                'empty: 1).', array_type=float, **ro)
        declare(self, 'frequency_scale', [], 'Per-joint factor on every '
                'mode frequency (empty: 1).', array_type=float, **ro)
        declare(self, 'initial_position', [], 'Per-joint initial position '
                '(at rest; empty: 0).', array_type=float, **ro)
        declare(self, 'options.coulomb', 0.0, 'Coulomb friction [N].', **ro)
        declare(self, 'options.saturation', 0.0, 'Input limit [N] (0: '
                'none).', **ro)
        declare(self, 'options.quantization', 0.0, 'Encoder resolution '
                '[unit] (0: none).', **ro)
        declare(self, 'options.noise_std', 0.0, 'Measurement noise std '
                '[unit].', **ro)
        declare(self, 'options.seed', 0, 'Noise seed (joint j: seed + j).',
                **ro)
        declare(self, 'options.delay', False, 'One-sample computational '
                'delay.', **ro)
        try:
            if self.mode not in ('lockstep', 'realtime'):
                raise ValueError("mode must be 'lockstep' or 'realtime', got"
                                 ' %r' % self.mode)
            values = {n: value(self, n) for n in PARAMS}
            if self.mode == 'realtime' and (values['options.coulomb'] > 0
                                            or values['options.delay']):
                raise ValueError('options.coulomb and options.delay are '
                                 'lockstep options (real time propagates '
                                 'the linear model between input changes)')
            self.plants = plants_from(values, len(self.joints), self.ts,
                                      self.substeps)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.pub_y = self.create_publisher(JointState, 'joint_states',
                                           DATA_QOS)
        self.pub_fine = self.create_publisher(JointTrajectory, 'output_fine',
                                              DATA_QOS)
        self.create_subscription(
            Float64MultiArray, 'effort_command', self._on_command,
            DATA_QOS if self.command_latched else INPUT_QOS)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/reset', self._on_reset)
        add_matched_service(self)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._fine = itf.FinePacker(self.joints, self.ts_ns, self.h_ns,
                                    self.substeps)
        self.u = np.zeros(len(self.joints))   # last valid input
        self.k = 0                   # next sample index
        self.run_start = None
        self.running = False
        self.waiting = False
        self.missed_inputs = 0
        self.rejected = 0
        self.steps = 0
        self._timeout_timer = None
        # Lockstep round trip y[k] published -> u[k] received [s], for the
        # log and the benchmarks.
        self.latencies = collections.deque(maxlen=100000)
        self._t_y = None
        if self.mode == 'lockstep':
            self.pub_clock = self.create_publisher(ClockMsg, '/clock', 10)
            if self.autostart:
                self._auto = self.create_timer(0.1, self._on_autostart,
                                               clock=self._steady)
        else:
            self._rt_setup()
        self.get_logger().info('plant: %d joints, %s, %s'
                               % (len(self.joints), self.mode,
                                  self.plants.sims[0].model))

    # -- services ------------------------------------------------------------

    def _on_autostart(self):
        if self.running or self.steps:
            self.destroy_timer(self._auto)
            return
        if self.count_publishers(self.resolve_topic_name(
                'effort_command')) > 0 and self.pub_y.get_subscription_count(
                ) > 0:
            self.destroy_timer(self._auto)
            self.begin()

    def _on_start(self, request, response):
        if self.mode != 'lockstep':
            response.success = False
            response.message = 'start is for lockstep mode'
            return response
        self.begin()
        response.success = True
        response.message = 'run started at sample %d' % self.k
        return response

    def _on_reset(self, request, response):
        self.stop()
        self.plants.reset()
        self.u[:] = 0.0
        response.success = True
        response.message = 'plant at rest; next sample %d' % self.k
        return response

    # -- lockstep ------------------------------------------------------------

    def begin(self):
        """Reset to the initial state and start a lockstep run."""
        self.stop()
        self.latencies.clear()
        self.plants.reset()
        self.u[:] = 0.0
        self.run_start = self.k
        self.running = True
        self._publish_sample()

    def stop(self):
        """End the run (idle)."""
        self.running = False
        self.waiting = False
        self._cancel_timeout()

    def _publish_sample(self):
        clock = ClockMsg()
        clock.clock = itf.to_time(self.k * self.ts_ns)
        self.pub_clock.publish(clock)
        self.pub_y.publish(itf.pack_joint_values(
            self.joints, self.k, self.ts_ns, self.plants.measure()))
        self._t_y = time.perf_counter()
        self.waiting = True
        if self.timeout > 0:
            # One timer for the whole run, re-armed per sample (cheaper
            # than creating one per sample on the hot path).
            if self._timeout_timer is None:
                self._timeout_timer = self.create_timer(
                    self.timeout, self._on_timeout, clock=self._steady)
            else:
                self._timeout_timer.reset()

    def _cancel_timeout(self):
        if self._timeout_timer is not None:
            self._timeout_timer.cancel()

    def _on_timeout(self):
        self._cancel_timeout()
        if not (self.running and self.waiting):
            return
        self.missed_inputs += 1
        self.get_logger().warn('no command for sample %d within %.3f s: held'
                               ' the last input (%d missed)'
                               % (self.k, self.timeout, self.missed_inputs),
                               throttle_duration_sec=1.0)
        self._advance()

    def _advance(self):
        self.waiting = False
        self._cancel_timeout()
        fine = self.plants.step(self.u)
        self.pub_fine.publish(self._fine.pack(self.k, fine.T))
        self.k += 1
        self.steps += 1
        if self.samples and self.k - self.run_start >= self.samples:
            self.stop()
            lat = sorted(self.latencies)
            med = lat[len(lat) // 2] * 1e6 if lat else math.nan
            self.get_logger().info(
                'run complete: %d samples, %d missed inputs, median y -> u '
                'round trip %.0f us' % (self.samples, self.missed_inputs,
                                        med))
            return
        self._publish_sample()

    def _on_command(self, msg):
        try:
            u = itf.unpack_command(msg, len(self.joints))
        except itf.InterfaceError as exc:
            reject(self, 'command', '%s; keeping the last valid input' % exc)
            return
        if self.mode == 'realtime':
            self._rt_input(u)
            return
        self.u = u
        if self.running and self.waiting:
            self.latencies.append(time.perf_counter() - self._t_y)
            self._advance()

    # -- real time -----------------------------------------------------------

    def _rt_setup(self):
        self._rt_t = None            # ns of the state
        self._rt_t0 = None           # ns where the simulation started
        self._rt_fine = {}           # grid ns -> true output per joint
        # (arrival ns, input) of every accepted command: for diagnostics
        # and for replaying a real-time run offline.
        self.input_events = collections.deque(maxlen=100000)
        self.create_timer(self.ts, self._rt_tick)

    def _rt_propagate(self, t_ns):
        """
        Record the fine points in [t_state, t_ns) and move the state there.

        The state's time never goes back: a tick that comes after an input
        which arrived later than the tick's sample instant changes nothing.
        """
        if self._rt_t is None:
            self._rt_t = self._rt_t0 = t_ns
            return
        if t_ns <= self._rt_t:
            return
        g = -(-self._rt_t // self.h_ns) * self.h_ns
        while g < t_ns:
            dt = (g - self._rt_t) * 1e-9
            self._rt_fine[g] = [s.output_after(dt, u) for s, u in
                                zip(self.plants.sims, self.u)]
            g += self.h_ns
        dt = (t_ns - self._rt_t) * 1e-9
        for s, u in zip(self.plants.sims, self.u):
            s.propagate(dt, u)
        self._rt_t = t_ns

    def _rt_input(self, u):
        now = self.get_clock().now().nanoseconds
        self._rt_propagate(now)
        self.u = u
        self.input_events.append((now, u.copy()))

    def _rt_tick(self):
        now = self.get_clock().now().nanoseconds
        k = now // self.ts_ns
        if self._rt_t is not None and k <= self.k:
            return                   # jitter: this sample is out already
        t_k = k * self.ts_ns
        self._rt_propagate(t_k)
        # Every period whose points all lie before the state is complete.
        for kk in sorted({g // self.ts_ns for g in self._rt_fine}):
            grid = [kk * self.ts_ns + i * self.h_ns
                    for i in range(self.substeps)]
            if grid[-1] >= self._rt_t:
                break
            if all(g in self._rt_fine for g in grid):
                self.pub_fine.publish(itf.pack_fine(
                    self.joints, kk, self.ts_ns, self.h_ns,
                    np.array([self._rt_fine[g] for g in grid])))
            for g in grid:
                self._rt_fine.pop(g, None)
        # y[k] is the output at k Ts exactly, even if the state is past it.
        true = self._rt_fine.get(t_k)
        if true is None:
            true = self.plants.outputs()
        self.k = k
        self.steps += 1
        self.pub_y.publish(itf.pack_joint_values(
            self.joints, k, self.ts_ns, [s.measure(y) for s, y in zip(
                self.plants.sims, true)]))


def main(args=None):
    """Run plant_simulator_node."""
    return run(PlantSimulatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
