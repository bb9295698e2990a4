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
``tuner --realtime``: learn theta by ILC trials on a live loop.

:func:`learn_live` runs the trials (:class:`~ff_snap_ros.apps.trials.Trials`)
and the norm-optimal update (:class:`ff_snap_ros.core.ilc.Learner`) with
the model-based gradient of the nominal model on the trial's offline twin,
or the data-driven one from injection trials on the move
(:mod:`ff_snap_ros.core.trials`).  :func:`write_outputs` writes the theta
params file, the convergence PNG and the JSON.  :func:`simulated_loop`
brings up the real-time plant simulator loop for a tuning without a
robot (``tuner --realtime`` without ``--attach``), with
:class:`CommandRelay` standing in for ros2_control on the topic-based
hardware path.  docs/tuning.md says how to tune a machine.
"""

import dataclasses
import os
import signal
import subprocess
import sys

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, \
    ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ff_snap_ros import bringup
from ff_snap_ros.apps import trials as trl
from ff_snap_ros.core import experiment, ilc
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import trials as tr
from ff_snap_ros.nodes import scheduling
from ff_snap_ros.nodes.common import INPUT_QOS, make_executor
from ff_snap_ros.recording import records

__all__ = ['CommandRelay', 'learn_live', 'run', 'simulated_loop',
           'write_outputs']


class Refused(RuntimeError):
    """A trial the tuner will not run (its effort is beyond the limit)."""


def learn_live(trials, setup, differentiator, n_trials=6, gradient='model',
               we=1.0, w_theta=0.0, w_delta=0.0, orders=ffm.DEFAULT_ORDERS,
               theta0=None, injection_fraction=0.5, dry_run=False,
               say=print):
    """
    Learn theta by trials on a live loop; return the tuning's record.

    Parameters
    ----------
    trials : ff_snap_ros.apps.trials.Trials
        The loop and the trial plan.
    setup : ff_snap_ros.core.experiment.Setup
        The nominal model, controller and timing (its plant is not used).
    differentiator : str
        The basis functions' differentiator (feedforward_node's).
    n_trials : int
        ILC trials (after the injection trials of a data-driven gradient).
    gradient : {'model', 'data'}
        The nominal model's gradient, or one measured by injection trials.
    we, w_theta, w_delta : float
        Weights (:mod:`ff_snap_ros.core.ilc`).
    theta0 : array_like, optional
        The first theta (default: feedforward_node's own).
    injection_fraction : float
        Size of an injection (:func:`ff_snap_ros.core.trials.injection_sizes`).
    orders : sequence of int
        Basis derivative orders.
    dry_run : bool
        Run the measuring trials, print the next theta, set nothing new.
    say : callable
        Called with each progress line.

    Returns
    -------
    dict
        ``method``, ``gradient``, ``error`` ('fine' or 'on-sample'),
        ``theta`` (last good), ``theta_next``, ``trials`` (TrialResult),
        ``status`` ('done', 'aborted', 'interrupted', 'dry-run', 'refused:
        ...', 'failed: ...'), ``radius``, ``max_effort``.

    """
    out = dict(method=differentiator, gradient=gradient,
               error='fine' if trials.fine else 'on-sample', trials=[],
               status='done', theta_next=None, radius=None, max_effort=None)
    trials.good = out['theta'] = trials.get_theta() if theta0 is None \
        else np.asarray(theta0, dtype=float).reshape(-1)
    try:
        guard = _EffortGuard(trials, differentiator, orders, out, say)
        _learn(trials, guard, setup, guard.orders, n_trials, gradient,
               (we, w_theta, w_delta), injection_fraction, dry_run, out, say)
    except KeyboardInterrupt:
        out['status'] = 'interrupted'
    except Refused as exc:
        out['status'] = 'refused: %s' % exc
    except (TimeoutError, ValueError, RuntimeError) as exc:
        out['status'] = 'failed: %s' % exc
    finally:
        trials.set_theta(trials.good)
        out['theta'] = trials.good
    return out


class _EffortGuard:
    """A trial's peak effort on the nominal model against ``max_effort``."""

    def __init__(self, trials, differentiator, orders, out, say):
        self.plan, self.diff = trials.plan, differentiator
        self.orders = ffm.check_orders(orders)
        self.say = say
        out['max_effort'] = self.max_effort = max_effort = \
            trials.max_effort()
        self.limit = None if max_effort is None else \
            trials.safety.effort_margin * max_effort
        if max_effort is None:
            say('feedback_node does not answer for max_effort: the '
                'peak-effort check is off')

    def limit_step(self, theta, proposed):
        """
        Return ``(theta_next, peak, share)``: the step shrunk to the limit.

        Raises Refused when ``theta`` itself is beyond it or no share of
        the step is left.
        """
        u0 = tr.predicted_effort(self.plan, self.diff, theta, self.orders)
        u1 = tr.predicted_effort(self.plan, self.diff, proposed, self.orders)
        if self.limit is None:
            return proposed, float(np.abs(u1).max()), 1.0
        share = tr.effort_scale(u0, u1, self.limit)
        if share is None or (share <= 0.0 and np.any(proposed != theta)):
            peak = np.abs(u0 if share is None else u1).max()
            why = ('theta %s needs a peak effort of %.3g on the nominal '
                   "model, beyond %.3g %% of feedback_node's max_effort "
                   '(%.3g)' % (_text(theta if share is None else proposed),
                               peak, 100 * self.limit / self.max_effort,
                               self.max_effort))
            self.say('REFUSED: %s' % why)
            raise Refused(why)
        if share < 1.0:
            self.say('  step shrunk to %.3g of itself: peak effort within '
                     "%.3g (%.3g %% of feedback_node's max_effort)"
                     % (share, self.limit,
                        100 * self.limit / self.max_effort))
        peak = float(np.abs(u0 + share * (u1 - u0)).max())
        return theta + share * (np.asarray(proposed) - theta), peak, share


def _learn(trials, guard, setup, orders, n_trials, gradient, weights,
           fraction, dry_run, out, say):
    """Run the trial sequence of :func:`learn_live` into ``out``."""
    plan, on_sample = trials.plan, not trials.fine
    g = ilc.model_gradient(plan.setup, orders, guard.diff, on_sample,
                           reference=plan.reference)
    theta, peak, _ = guard.limit_step(trials.good, trials.good)
    base = res = _learnable(trials, theta, 'ilc', out, say, peak)
    if base.aborted:
        out['status'] = 'aborted'
        return
    trials.good = theta
    if gradient == 'data':
        g = _data_gradient(trials, guard, setup, orders, g, base, fraction,
                           out, say)
        if g is None:
            out['status'] = 'aborted'
            return
    elif gradient != 'model':
        raise ValueError("gradient must be 'model' or 'data', got %r"
                         % (gradient,))
    learner = ilc.Learner(g, we=weights[0], w_theta=weights[1],
                          w_delta=weights[2])
    out['radius'] = learner.radius
    for j in range(n_trials):
        if j > 0:
            res = _learnable(trials, theta, 'ilc', out, say, peak,
                             (res.error, g, res.theta))
            if res.aborted:
                out['status'] = 'aborted'
                return
            trials.good = theta
        nxt, factor = tr.trust_region(theta, learner.update(theta, res.error),
                                      g, trials.safety.trust_region,
                                      res.error)
        if factor < 1.0:
            say('  step limited to %.3g of the ILC step (trust region)'
                % factor)
        nxt, peak, _ = guard.limit_step(theta, nxt)
        out['theta_next'] = nxt
        if dry_run:
            say('dry run: next theta %s (not set)' % _text(nxt))
            out['status'] = 'dry-run'
            return
        theta = nxt


def _learnable(trials, theta, kind, out, say, peak=None, before=None):
    """
    Run a trial until it is learnable; log each one.

    ``before``: ``(error, gradient, theta)`` of the trial this one steps
    from, for the jump test (:func:`ff_snap_ros.core.trials.jump_bound`).
    A trial repeated ``max_repeats`` times in a row is aborted (the last
    good theta set again, the loop sent to the start).
    """
    s = trials.safety
    for attempt in range(s.max_repeats + 1):
        res = trials.run(theta, kind, attempt, peak)
        if before is not None and res.learnable:
            bound = tr.jump_bound(before[0], before[1], theta - before[2],
                                  s.jump_factor)
            if tr.rms(res.error) > bound:
                res.repeat = True
                res.reason = 'RMS %.3g jumped beyond %.3g' % (
                    tr.rms(res.error), bound)
        given_up = res.repeat and attempt == s.max_repeats
        if given_up:
            res.aborted = True
            res.reason = '%d trials in a row to repeat (the last: %s)' % (
                s.max_repeats + 1, res.reason or 'missed %d' % res.missed)
        out['trials'].append(res)
        say(_progress(res, s.max_repeats))
        if given_up:
            trials.abort()
        if res.aborted or not res.repeat:
            return res


def _data_gradient(trials, guard, setup, orders, g_model, base, fraction,
                   out, say):
    """Measure G on the move: one injection trial per basis function."""
    jj, bb = setup.n_joints, len(orders)
    alpha = tr.injection_sizes(g_model, setup.theta(orders), jj, bb,
                               fraction)
    errors = []
    for b in range(bb):
        th = base.theta.reshape(jj, bb).copy()
        th[:, b] += alpha[:, b]
        th, peak, share = guard.limit_step(base.theta, th.reshape(-1))
        alpha[:, b] *= share
        res = _learnable(trials, th, 'injection', out, say, peak,
                         (base.error, g_model, base.theta))
        if res.aborted:
            return None
        errors.append(res.error)
    return ilc.model_gradient(
        trials.plan.setup, orders, None, not trials.fine,
        injection_run=lambda _, b: tr.injection_error(
            base.error, errors[b], alpha[:, b], jj))


def _text(theta):
    return np.array2string(np.asarray(theta), precision=5)


def _progress(res, max_repeats):
    """Return the one line of text a trial reports."""
    fine = '' if res.rms_fine is None else ', e(t) %.4e' % res.rms_fine
    if res.aborted:
        state = 'ABORTED (%s)' % res.reason
    elif res.repeat:
        state = 'repeat %d of at most %d (%s)' % (
            res.attempt + 1, max_repeats,
            res.reason or 'missed %d' % res.missed)
    else:
        state = 'missed %d' % res.missed
    if res.lost and not res.aborted:
        state += ' (%d never reached the tuner)' % res.lost
    if res.attempt and not res.repeat:
        state += ', attempt %d' % (res.attempt + 1)
    peak = '' if res.peak_effort is None else \
        ', peak effort %.3g' % res.peak_effort
    return ('trial %d [%s]: theta %s, RMS e[k] %.4e%s, %s%s, switch %s, '
            '%.1f s' % (res.index, res.kind, _text(res.theta),
                        res.rms_on_sample, fine, state, peak,
                        res.switch_sample, res.seconds))


def write_outputs(out_dir, result, setup, orders=ffm.DEFAULT_ORDERS):
    """Write theta_<method>.yaml, <method>_convergence.png and JSON."""
    from ff_snap_ros.apps import tuner
    os.makedirs(out_dir, exist_ok=True)
    name = result['method']
    paths = dict(params=os.path.join(out_dir, 'theta_%s.yaml' % name),
                 png=os.path.join(out_dir, '%s_convergence.png' % name),
                 json=os.path.join(out_dir, 'tuner_%s.json' % name))
    tuner.write_theta_yaml(paths['params'], result['theta'], setup.joints,
                           orders, name)
    ilc_trials = [t for t in result['trials'] if t.kind == 'ilc'
                  and not t.repeat and not t.aborted]
    key = 'rms_fine' if result['error'] == 'fine' else 'rms_on_sample'
    tuner.plot_convergence(paths['png'], {name: dict(
        errors=[getattr(t, key) for t in ilc_trials],
        lower_bound_rms=None)}, ylabel='RMS %s [rad]' % (
            'e(t)' if key == 'rms_fine' else 'e[k]'))
    nxt = result.get('theta_next')
    records.save_json(paths['json'], dict(
        method=name, gradient=result['gradient'], error=result['error'],
        status=result['status'], radius=result['radius'],
        max_effort=result.get('max_effort'),
        theta=[float(v) for v in result['theta']],
        theta_next=None if nxt is None else [float(v) for v in nxt],
        trials=[t.record() for t in result['trials']]))
    return paths


# -- the simulated machine -------------------------------------------------

#: rclcpp::QoS(1), the writer of ros2_control's topic-based hardware.
PLUGIN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


class CommandRelay(Node):
    """
    ros2_control's place on the topic-based path, for a simulated machine.

    Takes ``effort_command`` (what an effort controller gets) and writes
    each command as ``JointStateTopicSystem``'s write() does: a JointState
    on ``/robot_joint_commands`` with the joints' names, one effort each
    and the stamp ``now()``.
    """

    def __init__(self, joints, context=None, topic='/robot_joint_commands'):
        super().__init__('ff_snap_ros_command_relay', context=context)
        self.joints = list(joints)
        self.pub = self.create_publisher(JointState, topic, PLUGIN_QOS)
        self.create_subscription(Float64MultiArray, 'effort_command',
                                 self._on_command, INPUT_QOS)

    def _on_command(self, msg):
        out = JointState()
        out.header.stamp = self.get_clock().now().to_msg()
        out.name = self.joints
        out.effort = [float(v) for v in msg.data]
        self.pub.publish(out)


#: The relay's SCHED_FIFO priority: just above feedback_node, whose
#: commands it carries (bringup.PRIORITIES).
RELAY_PRIORITY = 71
#: The tuner's own SCHED_FIFO priority (``--priority``): below every loop
#: node's, above the normal processes of a loaded machine, whose load
#: otherwise delays the tuner's reading of its topics by seconds.
TUNER_PRIORITY = 50


def start_relay(joints, domain_id=None, workdir='.'):
    """Start a :class:`CommandRelay` process; return its Popen."""
    env = dict(os.environ)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    os.makedirs(workdir, exist_ok=True)
    log = open(os.path.join(workdir, 'command_relay.log'), 'ab')
    return subprocess.Popen(
        [sys.executable, '-m', 'ff_snap_ros.apps.tuner_realtime', 'relay']
        + list(joints), env=env, stdout=log, stderr=subprocess.STDOUT)


def stop_relay(proc):
    """Stop a relay process (SIGINT, then SIGKILL after 10 s)."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _relay_main(joints):
    """Run a CommandRelay under SCHED_FIFO until SIGINT."""
    from ff_snap_ros.nodes import common
    scheduling.apply(RELAY_PRIORITY, False)
    return common.run(lambda: CommandRelay(joints))


def simulated_loop(setup, differentiator, out_dir, domain_id=None,
                   command_interface='forward_command', theta=None):
    """
    Return a Bringup of the real-time loop around the plant simulator.

    The loop as on a machine: trajectory_node holds the start until a goal
    comes, the logger records one continuous run, the nodes under
    ``SCHED_FIFO`` (:data:`ff_snap_ros.bringup.PRIORITIES`), as processes.
    ``command_interface='topic_based'``: the plant reads
    ``/robot_joint_commands`` (a :class:`CommandRelay` must run) and every
    command acts on its arrival.
    """
    rest = dataclasses.replace(setup, move=dict(setup.move, moves=(0.0,)))
    actuation = 'synchronous'
    if command_interface == 'topic_based':
        actuation = 'on_arrival'
    cfgs = bringup.node_configs(rest, differentiator, theta=theta,
                                output_dir=os.path.join(out_dir, 'loop'),
                                run_name='tuning', realtime=True,
                                thread_priority=bringup.PRIORITIES,
                                actuation=actuation)
    for cfg in cfgs:
        if cfg.exe == 'logger_node':
            cfg.params['samples'] = 0
        if cfg.exe == 'plant_simulator_node':
            cfg.params['command_interface'] = command_interface
    return bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                           workdir=os.path.join(out_dir, 'processes'))


def run(args, setup, say=print):
    """Console entry of ``tuner --realtime``: every differentiator asked."""
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    safety = trl.Safety(**{f.name: getattr(args, f.name)
                           for f in dataclasses.fields(trl.Safety)
                           if getattr(args, f.name, None) is not None})
    status = 0
    for diff in args.differentiators:
        say('== %s on a live loop: %d trials, %s gradient'
            % (diff, args.trials, args.gradient))
        result = _run_one(args, setup, diff, safety, out, say)
        paths = write_outputs(out, result, setup)
        say('%s: %s; theta %s (%s error); wrote %s'
            % (diff, result['status'], _text(result['theta']),
               result['error'], ', '.join(sorted(paths.values()))))
        if result['status'] not in ('done', 'dry-run'):
            status = 1
        if result['status'] == 'interrupted':
            break               # Ctrl-C ends the whole tuning
    return status


def _run_one(args, setup, diff, safety, out, say):
    """Tune one differentiator, on the attached or a simulated loop."""
    loop = relay = None
    if not args.attach:
        loop = simulated_loop(setup, diff, os.path.join(out, diff),
                              args.domain_id, args.command_interface)
        loop.start()
        if args.command_interface == 'topic_based':
            relay = start_relay(setup.joints, args.domain_id,
                                loop.workdir)
    ctx = executor = None
    try:
        if loop is not None:
            loop.wait_for_graph(60)
        # The tuner's own context and executor, as when it attaches to a
        # machine's loop (the bringup's are not spun during the trials).
        ctx = rclpy.Context()
        kw = {} if args.domain_id is None else dict(domain_id=args.domain_id)
        rclpy.init(context=ctx, **kw)
        executor = make_executor('single', ctx)
        # Ctrl-C as KeyboardInterrupt in the trials (rclpy's own handler
        # would shut the contexts down under them).
        previous = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            with scheduling.while_fifo(args.priority) as problems:
                for p in problems:
                    say('tuner: %s; it runs at the normal priority' % p)
                return _tune_on(args, setup, diff, safety, ctx, executor,
                                say)
        finally:
            signal.signal(signal.SIGINT, previous)
    finally:
        if executor is not None:
            executor.shutdown()
        if ctx is not None:
            rclpy.try_shutdown(context=ctx)
        if relay is not None:
            stop_relay(relay)
        if loop is not None:
            loop.stop()


def _tune_on(args, setup, diff, safety, ctx, executor, say):
    """Create the tuner's node on ``executor`` and tune."""
    live = trl.LiveLoop(ctx, setup.joints, setup.ts, setup.substeps)
    executor.add_node(live)
    try:
        _wait_for_loop(live, executor)
        fine = {'fine': True, 'on-sample': False}.get(args.error)
        if fine is None:
            fine = not args.on_sample and live.fine_available()
        plan = tr.plan_trial(setup)
        trials = trl.Trials(live, executor, plan, safety, fine=fine)
        theta0 = dict(current=None, nominal=setup.theta().reshape(-1),
                      zero=np.zeros(setup.theta().size))[args.theta0]
        return learn_live(trials, setup, diff, args.trials, args.gradient,
                          args.we, args.w_theta, args.w_delta,
                          theta0=theta0, dry_run=args.dry_run,
                          injection_fraction=args.injection_fraction,
                          say=say)
    finally:
        executor.remove_node(live)
        live.destroy_node()


def _wait_for_loop(live, executor, timeout=60.0):
    """Wait until the loop's measurement, reference and theta are there."""
    from ff_snap_ros.nodes.common import spin_until
    if not spin_until(executor, lambda: live.y and live.r and
                      live.params.services_are_ready(), timeout):
        raise TimeoutError('no loop: joint_states %d, reference %d samples, '
                           'feedforward_node parameters %s'
                           % (len(live.y), len(live.r),
                              live.params.services_are_ready()))
    # Every node's first /diagnostics report (they come once a second).
    spin_until(executor, lambda: False, 1.5)


def default_setup(args):
    """Return the setup of a real-time tuning: D of one period, compensated."""
    from ff_snap_ros.apps import tuner
    delay = experiment.realtime_delay()
    if args.command_interface == 'topic_based':
        delay = 0.0             # commands act on their arrival
    return dataclasses.replace(tuner._setup(args, args.seed),
                               actuation_delay=delay)


if __name__ == '__main__':
    if sys.argv[1:2] != ['relay']:
        raise SystemExit('usage: python -m ff_snap_ros.apps.tuner_realtime '
                         'relay JOINT...')
    raise SystemExit(_relay_main(sys.argv[2:]))
