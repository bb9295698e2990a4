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
Learning theta over the ROS loop: norm-optimal ILC trials (console: tuner).

Each trial: set theta on feedforward_node through its parameter service,
reset every node (the plant to its initial state), run the reference once
in lockstep, take the logger's record of e(t), compute the next theta
(:class:`ff_snap_ros.core.ilc.Learner`).  :func:`offline_trials` runs the
same sequence with the offline loop, for comparison.
"""

import argparse
import math
import os
import sys
import time

import numpy as np
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from ff_snap_ros import bringup
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import experiment, ilc, loop, methods
from ff_snap_ros.core.plant import PlantOptions
from ff_snap_ros.recording import records

__all__ = ['RosTrials', 'learn', 'main', 'offline_trials', 'plot_convergence',
           'write_theta_yaml']


def offline_trials(setup, learner, theta0, trials, differentiator,
                   orders=ffm.DEFAULT_ORDERS, on_sample=False,
                   reference=None):
    """
    Run ILC trials on the offline loop (``reference``: not the setup's).

    Returns
    -------
    thetas : list of ndarray (J * B,)
        theta_0 ... theta_trials.
    errors : list of ndarray
        e_j of every trial j = 0 ... trials-1.

    """
    jj, bb = setup.n_joints, len(orders)
    thetas, errors = [np.asarray(theta0, dtype=float).reshape(-1)], []
    for _ in range(trials):
        res = loop.run_method(setup, differentiator,
                              theta=thetas[-1].reshape(jj, bb),
                              orders=orders, reference=reference)
        errors.append(ilc.trial_error(res, on_sample))
        thetas.append(learner.update(thetas[-1], errors[-1]))
    return thetas, errors


class RosTrials:
    """
    Persistent ROS loop for trials; the nodes live across trials.

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
    differentiator : str
        A feedforward method (:data:`ff_snap_ros.core.methods.METHODS`).
    orders : sequence of int
    out : str
        Folder of the logger's run files.
    processes, domain_id, executor
        See :class:`ff_snap_ros.bringup.Bringup`.
    injection : bool
        Data-driven gradient trials (reference at rest for the feedback).
    **config
        Further keywords of :func:`ff_snap_ros.bringup.node_configs`
        (``fine_layout``, ``fine_batch``).

    """

    def __init__(self, setup, differentiator, orders=ffm.DEFAULT_ORDERS,
                 out='.', processes=False, domain_id=None, executor='events',
                 injection=False, **config):
        self.setup, self.orders, self.out = setup, tuple(orders), out
        self.trial = 0
        # Run files are never overwritten: injection trials get a name of
        # their own, so a later loop in the same folder does not collide.
        self.prefix = '%s_%s' % ('inject' if injection else 'trial',
                                 differentiator)
        th = np.zeros((setup.n_joints, len(self.orders)))
        cfgs = bringup.node_configs(setup, differentiator, theta=th,
                                    orders=self.orders, output_dir=out,
                                    run_name=self.prefix,
                                    injection=injection, **config)
        self.bringup = bringup.Bringup(cfgs, processes=processes,
                                       domain_id=domain_id,
                                       executor=executor)

    def __enter__(self):
        """Bring the loop up."""
        self.bringup.start()
        self.bringup.wait_for_graph(60)
        w = self.bringup.watcher
        self.params = AsyncParameterClient(w, 'feedforward_node')
        self.logger_params = AsyncParameterClient(w, 'logger_node')
        return self

    def __exit__(self, *exc):
        """Tear the loop down."""
        self.bringup.stop()

    def _set(self, client, **values):
        b = self.bringup
        if not b.spin_until(lambda: client.services_are_ready(), 30):
            raise TimeoutError('parameter services not available')
        fut = client.set_parameters([Parameter(k, value=v)
                                     for k, v in values.items()])
        if not b.spin_until(fut.done, 30):
            raise TimeoutError('set_parameters did not answer')
        for res in fut.result().results:
            if not res.successful:
                raise ValueError('parameter refused: %s' % res.reason)

    def run(self, theta):
        """
        One trial with ``theta`` (flat, joint-major); returns the record.

        The record is the logger's run file as arrays (schema in
        :mod:`ff_snap_ros.recording.records`).  ``theta=None`` leaves
        feedforward_node's theta as it is (a model inversion has none).
        """
        name = '%s_%03d' % (self.prefix, self.trial)
        self.trial += 1
        if theta is not None:
            self._set(self.params,
                      theta=[float(v) for v in np.ravel(theta)])
        records.remove_run(self.out, name)
        self._set(self.logger_params, run_name=name)
        b = self.bringup
        t0 = time.time()
        b.reset()
        b.run(self.setup.samples)
        path = os.path.join(self.out, name)
        b.wait_for_file(path + '.json', t0, timeout=60)
        return records.load_run(path + '.npz')


def learn(setup, differentiator, trials=3, gradient='model', we=1.0,
          w_theta=0.0, w_delta=0.0, on_sample=False,
          orders=ffm.DEFAULT_ORDERS, ros=True, out='.', processes=False,
          domain_id=None, progress=print):
    """
    Learn theta by ILC, over ROS (``ros=True``) or offline.

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        True plant (may be mismatched), nominal model, noise options.
    differentiator : str
        A feedforward method (:data:`ff_snap_ros.core.methods.METHODS`).
        Which differentiator makes the basis functions.
    trials : int
        Trial budget (after the gradient trials, if data-driven).
    gradient : {'model', 'data'}
        Model-based from the nominal closed loop, or data-driven from one
        injection trial per basis function on the (true) loop.
    we, w_theta, w_delta : float
        Weights (see :mod:`ff_snap_ros.core.ilc`).
    on_sample : bool
        Learn from e[k] only instead of e(t) on the fine grid.
    orders : sequence of int
        Basis derivative orders.
    ros, out, processes, domain_id
        Where the trials run.
    progress : callable
        Called with a line of text per trial (None: silent).

    Returns
    -------
    dict
        ``thetas``, ``errors`` (RMS per trial), ``gradient`` (G),
        ``radius`` (spectral radius), ``optimum`` (the least-squares theta
        of this G), ``lower_bound_rms`` (free u_ff per sample, on the loop
        the trials run on).

    """
    orders = ffm.check_orders(orders)
    say = progress or (lambda *_: None)
    where = (out, processes, domain_id)
    g = _gradient(setup, differentiator, orders, gradient, on_sample, ros,
                  where, say)
    learner = ilc.Learner(g, we=we, w_theta=w_theta, w_delta=w_delta)
    theta = np.zeros(setup.n_joints * len(orders))
    if ros:
        thetas, rms = _ros_trials(setup, differentiator, orders, learner,
                                  theta, trials, on_sample, where, say)
    else:
        thetas, errs = offline_trials(setup, learner, theta, trials,
                                      differentiator, orders, on_sample)
        rms = [float(np.sqrt(np.mean(e * e))) for e in errs]
    e0 = ilc.trial_error(loop.run(setup), on_sample)
    _, e_star = ilc.lower_bound(setup, on_sample, plant='true')
    return dict(thetas=thetas, errors=rms, gradient=g,
                radius=learner.radius, optimum=learner.optimum(e0),
                lower_bound_rms=float(np.sqrt(np.mean(e_star ** 2))))


def _gradient(setup, differentiator, orders, gradient, on_sample, ros, where,
              say):
    """Return the ILC gradient G of :func:`learn` (``gradient``)."""
    jj, bb = setup.n_joints, len(orders)

    def injection_offline(nominal, b):
        th = np.zeros((jj, bb))
        th[:, b] = 1.0
        return ilc.trial_error(loop.run_method(
            setup, differentiator, theta=th, orders=orders, injection=True),
            on_sample)

    if gradient == 'model':
        return ilc.model_gradient(setup, orders, differentiator, on_sample)
    if gradient == 'data' and not ros:
        return ilc.model_gradient(setup, orders, differentiator, on_sample,
                                  injection_run=injection_offline)
    if gradient == 'data':
        return _data_gradient(setup, differentiator, orders, on_sample,
                              where, say)
    raise ValueError("gradient must be 'model' or 'data', got %r"
                     % (gradient,))


def _data_gradient(setup, differentiator, orders, on_sample, where, say):
    """Measure G over ROS: one injection trial per basis function."""
    jj, bb = setup.n_joints, len(orders)
    with RosTrials(setup, differentiator, orders, *where,
                   injection=True) as rt:
        def injection_over_ros(nominal, b):
            th = np.zeros((jj, bb))
            th[:, b] = 1.0
            e = ilc.trial_error(rt.run(th), on_sample)
            say('gradient trial %d/%d done' % (b + 1, bb))
            return e
        return ilc.model_gradient(setup, orders, differentiator, on_sample,
                                  injection_run=injection_over_ros)


def _ros_trials(setup, differentiator, orders, learner, theta, trials,
                on_sample, where, say):
    """Run the ILC trials over ROS; the thetas and each trial's RMS e."""
    thetas, rms = [theta], []
    with RosTrials(setup, differentiator, orders, *where) as rt:
        for j in range(trials):
            e = ilc.trial_error(rt.run(theta), on_sample)
            rms.append(float(np.sqrt(np.mean(e * e))))
            theta = learner.update(theta, e)
            thetas.append(theta)
            say('trial %d: RMS e = %.4e, next theta = %s'
                % (j, rms[-1], np.array2string(theta, precision=5)))
    return thetas, rms


def write_theta_yaml(path, theta, joints, orders, differentiator):
    """Write theta as a params file feedforward_node loads directly."""
    return bringup.write_params_file(path, 'feedforward_node', {
        'joints': list(joints), 'orders': list(orders),
        'differentiator': differentiator,
        'theta': [float(v) for v in np.ravel(theta)]})


def plot_convergence(path, results, ylabel='RMS e(t) [rad]'):
    """
    Plot each result's RMS per trial (semilog) as a PNG.

    ``results``: name -> dict with ``errors`` (one RMS per trial) and
    ``lower_bound_rms`` (a dotted line, or None).
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, res in results.items():
        ax.semilogy(range(len(res['errors'])), res['errors'], 'o-',
                    label=name)
        if res.get('lower_bound_rms') is not None:
            ax.axhline(res['lower_bound_rms'], ls=':', color='k')
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel('trial')
    ax.set_ylabel(ylabel)
    ax.set_title('Norm-optimal ILC with basis functions (dotted: lower '
                 'bound)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    fig.tight_layout()
    records.atomic_write(path, lambda f: fig.savefig(f, format='png',
                                                     dpi=120))
    plt.close(fig)


def main(argv=None):
    """Console script: learn theta over the ROS loop, bd and/or mr."""
    args = _parser().parse_args(argv)
    if args.realtime:
        from ff_snap_ros.apps import tuner_realtime
        return tuner_realtime.run(args, tuner_realtime.default_setup(args))
    setup = _setup(args, args.seed)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    results = {}
    for diff in args.differentiators:
        print('== %s: %d trials, %s gradient, %s error'
              % (diff, args.trials, args.gradient,
                 'on-sample' if args.on_sample else 'continuous-time'))
        try:
            res = _learn(args, setup, diff, out)
        except ValueError as exc:
            print('tuner: %s' % exc, file=sys.stderr)
            return 2
        results[diff] = res
        if args.seeds > 1:
            _seed_spread(args, diff, res, out)
        th = res['thetas'][-1]
        write_theta_yaml(os.path.join(out, 'theta_%s.yaml' % diff), th,
                         setup.joints, ffm.DEFAULT_ORDERS, diff)
        print('spectral radius %.3g; lower bound (free u_ff) RMS %.4e'
              % (res['radius'], res['lower_bound_rms']))
    _report(args, setup, results, out)
    return 0 if all(math.isfinite(r['errors'][-1]) for r in results.values()
                    ) else 1


def _parser():
    """Return the tuner's argument parser."""
    p = argparse.ArgumentParser(prog='tuner', description=__doc__.split(
        '\n')[1])
    p.add_argument('--differentiators', nargs='+', default=['bd', 'mr'],
                   choices=[m.name for m in methods.METHODS.values()
                            if m.learnable])
    p.add_argument('--trials', type=int, default=3)
    p.add_argument('--gradient', choices=('model', 'data'), default='model')
    p.add_argument('--on-sample', action='store_true',
                   help='learn from e[k] only (default: e(t), 250 us grid)')
    p.add_argument('--we', type=float, default=1.0)
    p.add_argument('--w-theta', type=float, default=0.0)
    p.add_argument('--w-delta', type=float, default=0.0)
    p.add_argument('--mass-scale', type=float, default=1.0,
                   help='true plant mass / nominal (model mismatch)')
    p.add_argument('--frequency-scale', type=float, default=1.0,
                   help='true plant resonance / nominal (model mismatch)')
    p.add_argument('--noise-std', type=float, default=0.0)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--seeds', type=int, default=1,
                   help='with --noise-std: learn once per seed (seed, '
                   'seed+1, ...) and report the spread of the learned theta')
    p.add_argument('--processes', action='store_true')
    p.add_argument('--offline', action='store_true',
                   help='run the trials on the offline loop, not over ROS')
    p.add_argument('--out', default='out/tuner')
    p.add_argument('--domain-id', type=int, default=None)
    _realtime_arguments(p)
    return p


def _realtime_arguments(p):
    """Add the options of ``--realtime`` (docs/tuning.md)."""
    from ff_snap_ros.apps.trials import Safety
    from ff_snap_ros.apps.tuner_realtime import TUNER_PRIORITY
    s = Safety()
    g = p.add_argument_group('real time (trials on a live loop)')
    g.add_argument('--realtime', action='store_true',
                   help='trials on a live loop: goals, no reset '
                   '(docs/tuning.md)')
    g.add_argument('--attach', action='store_true',
                   help='use the running loop (a machine) instead of '
                   'bringing up the real-time plant simulator')
    g.add_argument('--dry-run', action='store_true',
                   help='run the measuring trials, print the next theta, '
                   'do not set it')
    g.add_argument('--error', choices=('auto', 'on-sample', 'fine'),
                   default='auto', help='what to learn from: e[k] from '
                   'joint_states and reference, or e(t) from the logger '
                   '(auto: e(t) when a plant sends output_fine)')
    g.add_argument('--theta0', choices=('current', 'nominal', 'zero'),
                   default='current', help="start from feedforward_node's "
                   "theta, the nominal model's physical theta, or zero")
    g.add_argument('--injection-fraction', type=float, default=0.5,
                   help='data gradient: each injection changes the error '
                   "by this fraction of the nominal feedforward's effect")
    g.add_argument('--command-interface', default='forward_command',
                   choices=('forward_command', 'topic_based'),
                   help="the simulated plant's command path")
    g.add_argument('--trust-region', type=float, default=s.trust_region,
                   help='largest step: predicted |G dtheta| over '
                   'max(|G theta|, |e|)')
    g.add_argument('--abort-error', type=float, default=s.abort_error,
                   help='|e[k]| that aborts a trial [rad]')
    g.add_argument('--max-missed', type=int, default=s.max_missed,
                   help='a trial with more missed samples is repeated')
    g.add_argument('--max-repeats', type=int, default=s.max_repeats,
                   help='repeats of one trial, then the tuning aborts')
    g.add_argument('--jump-factor', type=float, default=s.jump_factor,
                   help='a trial whose RMS error exceeds this factor times '
                   'that of the trial before plus the predicted change is '
                   'repeated')
    g.add_argument('--priority', type=int, default=TUNER_PRIORITY,
                   help='SCHED_FIFO priority of the tuner during the '
                   'tuning, below the loop nodes (0: the normal scheduler)')
    g.add_argument('--effort-margin', type=float, default=s.effort_margin,
                   help="share of feedback_node's max_effort a trial's "
                   'peak effort may reach on the nominal model')
    g.add_argument('--settle-error', type=float, default=s.settle_error,
                   help='settled: RMS e[k] over the last samples [rad]')
    g.add_argument('--settle-velocity', type=float,
                   default=s.settle_velocity,
                   help='settled: mean velocity and |r\'| [rad/s]')
    g.add_argument('--settle-timeout', type=float, default=s.settle_timeout)


def _setup(args, seed):
    """Return the paper's setup with the plant and noise of ``args``."""
    return experiment.paper_setup(
        mass_scale=(args.mass_scale,),
        frequency_scale=(args.frequency_scale,),
        options=PlantOptions(noise_std=args.noise_std, seed=seed))


def _learn(args, setup, diff, out, progress=print):
    """Learn theta for ``diff`` on ``setup`` as ``args`` say."""
    return learn(setup, diff, args.trials, args.gradient, args.we,
                 args.w_theta, args.w_delta, args.on_sample,
                 ros=not args.offline, out=os.path.join(out, diff),
                 processes=args.processes, domain_id=args.domain_id,
                 progress=progress)


def _seed_spread(args, diff, res, out):
    """Learn once more per further seed; add the theta's mean and std."""
    finals = [res['thetas'][-1]]
    for extra in range(1, args.seeds):
        finals.append(_learn(args, _setup(args, args.seed + extra), diff,
                             out, progress=None)['thetas'][-1])
    finals = np.array(finals)
    res['seed_mean'] = finals.mean(axis=0)
    res['seed_std'] = finals.std(axis=0, ddof=1)
    print('theta over %d seeds: mean %s, std %s (%s %% of the mean)'
          % (args.seeds, np.array2string(res['seed_mean'], precision=4),
             np.array2string(res['seed_std'], precision=2),
             np.array2string(100 * res['seed_std'] / np.abs(
                 res['seed_mean']), precision=2)))


def _report(args, setup, results, out):
    """Print the trials' table and the final thetas; write PNG and JSON."""
    m, d = setup.nominal.m, setup.theta()[0, 2]
    print('\ntrial  ' + '  '.join('%-44s' % ('%s: RMS e, theta (c, m, D)' % k)
                                  for k in results))
    for j in range(args.trials):
        cells = []
        for res in results.values():
            th = res['thetas'][j]
            cells.append('%.4e  [%+.3e %.4e %.4e]' % (
                res['errors'][j], th[0], th[1], th[2]))
        print('%-5d  %s' % (j, '  '.join(cells)))
    print('\nnominal m = %.4e, D = %.4e (eq. 8)' % (m, d))
    for name, res in results.items():
        th = res['thetas'][-1]
        print('%s final theta: m %+.2f %%, D %+.2f %% of nominal; wrote %s'
              % (name, 100 * (th[1] / m - 1), 100 * (th[2] / d - 1),
                 os.path.join(out, 'theta_%s.yaml' % name)))
    plot_convergence(os.path.join(out, 'ilc_convergence.png'), results)
    records.save_json(os.path.join(out, 'ilc.json'), {
        k: {'thetas': [t.tolist() for t in v['thetas']],
            'errors': v['errors'], 'radius': v['radius'],
            'lower_bound_rms': v['lower_bound_rms'],
            'seed_mean': np.asarray(v.get('seed_mean', [])).tolist(),
            'seed_std': np.asarray(v.get('seed_std', [])).tolist()}
        for k, v in results.items()})


if __name__ == '__main__':
    raise SystemExit(main())
