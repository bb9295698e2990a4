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

"""Console scripts: the closed-loop demo, the basis table, the Bode plot."""

import argparse
import math
import os
import sys
import time

import numpy as np

from ff_snap_ros.apps import plots
from ff_snap_ros.core import differentiators as dif
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import experiment
from ff_snap_ros.core import loop
from ff_snap_ros.core import methods
from ff_snap_ros.core import metrics
from ff_snap_ros.recording import records

__all__ = ['basis_table_main', 'bode_main', 'compare', 'demo_main',
           'max_relative_difference', 'summary_of']

KEYS = ('rms', 'max', 'rms_on_sample', 'rms_intersample',
        'rms_acceleration', 'rms_constant_velocity', 'rms_settling')


def summary_of(data_or_result):
    """Metrics of every joint from a run record or an offline result."""
    if isinstance(data_or_result, dict):
        s = metrics.summarize(data_or_result['t_fine'],
                              data_or_result['e_fine'],
                              int(data_or_result['substeps']),
                              data_or_result['phase'])
    else:
        s = data_or_result.summary()
    return s


def compare(setup, methods=methods.NAMES, processes=False, out='.',
            domain_id=None, executor='events', progress=True,
            theta=None, remaps=None):
    """
    Run each method over ROS and offline; return both sets of summaries.

    Returns
    -------
    ros, offline : dict
        method -> summary (:func:`ff_snap_ros.core.metrics.summarize`).
    records_ : dict
        method -> run record (arrays) as the logger wrote it.
    timing : dict
        method -> (wall seconds of the run, simulated seconds).

    """
    from ff_snap_ros import bringup
    ros, offline, recs, timing = {}, {}, {}, {}
    for method in methods:
        records.remove_run(out, method)
        cfgs = bringup.node_configs(setup, method, theta=theta,
                                    output_dir=out)
        t_start = time.time()
        with bringup.Bringup(cfgs, processes=processes,
                             domain_id=domain_id, executor=executor,
                             remaps=remaps) as b:
            b.wait_for_graph(timeout=60.0)
            b.reset()

            def show(n, total, method=method):
                if progress:
                    sys.stdout.write('\r  %-13s %5.1f%%' % (method,
                                                            100.0 * n / total))
                    sys.stdout.flush()
            wall = b.run(setup.samples, progress=show)
            b.wait_for_file(os.path.join(out, method + '.json'), t_start)
        if progress:
            sys.stdout.write('\r  %-13s done in %.2f s (%.1fx real time)\n'
                             % (method, wall, setup.samples * setup.ts
                                / wall))
        timing[method] = (wall, setup.samples * setup.ts)
        recs[method] = records.load_run(os.path.join(out, method + '.npz'))
        ros[method] = summary_of(recs[method])
        offline[method] = loop.run_method(
            setup, method, theta=theta).summary()
    return ros, offline, recs, timing


def _table(summaries, ref='mr'):
    head = ('method', 'RMS', 'max', 'on-sample', 'intersample', 'accel',
            'const vel', 'settling', 'RMS/mr')
    rows = [head]
    base = summaries.get(ref, {}).get('all', {}).get('rms', math.nan)
    for method, s in summaries.items():
        j = s['joints'][0] if len(s['joints']) == 1 else None
        allj = s['all']
        vals = [allj['rms'],
                max(r['max'] for r in s['joints']),
                allj['rms_on_sample'], allj['rms_intersample']]
        for key in KEYS[4:]:
            vals.append(j[key] if j else math.sqrt(np.mean(
                [r[key] ** 2 for r in s['joints']])))
        rows.append([methods.method(method).label] + ['%.3e' % v for v in vals]
                    + ['%.1f' % (allj['rms'] / base)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ['  '.join(c.ljust(w) if i == 0 else c.rjust(w)
                       for i, (c, w) in enumerate(zip(r, widths)))
             for r in rows]
    lines.insert(1, '-' * len(lines[0]))
    return '\n'.join(lines)


def max_relative_difference(a, b):
    """Largest relative difference over all joints and metric keys."""
    worst = 0.0
    for ja, jb in zip(a['joints'], b['joints']):
        for key, va in ja.items():
            vb = jb[key]
            if math.isnan(va) and math.isnan(vb):
                continue
            worst = max(worst, abs(va - vb) / max(abs(vb), 1e-300))
    return worst


def demo_main(argv=None):
    """Run the paper's experiment over ROS: bd against mr, and baselines."""
    p = argparse.ArgumentParser(
        prog='demo', description='Closed-loop comparison of feedforward '
        'differentiators on the paper\'s two-inertia stage, run through '
        'the ROS 2 nodes in lockstep.')
    p.add_argument('--out', default='ff_snap_ros_demo',
                   help='output folder (default: %(default)s)')
    p.add_argument('--processes', action='store_true',
                   help='run each node as its own process (ros2 run '
                   'resolution) instead of all in this process')
    p.add_argument('--methods', nargs='+', default=list(methods.NAMES),
                   choices=methods.NAMES)
    p.add_argument('--joints', type=int, default=1)
    p.add_argument('--domain-id', type=int, default=None)
    p.add_argument('--executor', default='events',
                   choices=('events', 'single'))
    args = p.parse_args(argv)
    setup = experiment.paper_setup(n_joints=args.joints)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    print('ff_snap_ros demo: m=%g, k=%g, zeta=%g, w=2pi*%g rad/s; Ts=%g ms,'
          ' e(t) on a %g us grid; %d samples; nodes %s'
          % (setup.plant.m, setup.plant.k[0], setup.plant.zeta[0],
             setup.plant.omega[0] / (2 * math.pi), setup.ts * 1e3,
             setup.ts / setup.substeps * 1e6, setup.samples,
             'as processes' if args.processes else 'in one process'))
    ros, offline, recs, timing = compare(
        setup, args.methods, processes=args.processes, out=out,
        domain_id=args.domain_id, executor=args.executor)
    print()
    print('continuous-time error e(t) [rad], RMS over the run:')
    print(_table(ros))
    agree = max(max_relative_difference(ros[m], offline[m]) for m in ros)
    print('\nROS pipeline vs offline pipeline: max relative difference of '
          'all metrics %.1e' % agree)
    if 'bd' in ros and 'mr' in ros:
        ratio = ros['bd']['all']['rms'] / ros['mr']['all']['rms']
        print('mr beats bd on continuous-time RMS error by %.1fx' % ratio)
    first = next(iter(recs.values()))
    plots.errors(os.path.join(out, 'fig8_error.png'), first['t_fine'],
                 {methods.method(m).label: recs[m]['e_fine'][0]
                  for m in ('bd', 'mr') if m in recs}, first['phase'][0],
                 title='Tracking error e(t): bd vs mr (Fig. 8)')
    plots.errors(os.path.join(out, 'all_methods_error.png'),
                 first['t_fine'],
                 {methods.method(m).label: recs[m]['e_fine'][0] for m in recs
                  if methods.method(m).feedforward}, first['phase'][0],
                 title='Tracking error e(t), every feedforward')
    plots.bode(os.path.join(out, 'fig6_bode.png'), setup.plant, setup.ts)
    records.save_json(os.path.join(out, 'comparison.json'), {
        'ros': ros, 'offline': offline,
        'max_relative_difference': agree,
        'timing': {m: {'wall_s': w, 'simulated_s': s,
                       'real_time_factor': s / w}
                   for m, (w, s) in timing.items()}})
    print('wrote %s (fig8_error.png, all_methods_error.png, fig6_bode.png, '
          'comparison.json, <method>.npz/.json/.png)' % out)
    return 0


def basis_table_main(argv=None):
    """Print Psi_bd and Psi_mr for the paper's setup around the first move."""
    p = argparse.ArgumentParser(prog='basis_table', description=(
        'Offline basis functions of the paper\'s setup, as a table.'))
    p.add_argument('--samples', type=int, default=40)
    args = p.parse_args(argv)
    setup = experiment.paper_setup()
    k = np.arange(setup.samples + 8)
    x = setup.reference.evaluate(k * setup.ts)[0]
    cols = {d: ffm.basis(x, setup.ts, (2, 4), d) for d in ('bd', 'mr')}
    print('k   t[ms]    r\'\'(kTs)     acc bd       acc mr      '
          'r\'\'\'\'(kTs)    snap bd      snap mr')
    for i in range(min(args.samples, setup.samples)):
        print('%-3d %6.1f %12.4e %12.4e %12.4e %12.4e %12.4e %12.4e'
              % (i, i * setup.ts * 1e3, x[i, 2], cols['bd'][i, 0],
                 cols['mr'][i, 0], x[i, 4], cols['bd'][i, 1],
                 cols['mr'][i, 1]))
    co = dif.mr_coefficients(4, setup.ts)
    print('\nB~^-1 of xi_mr^4 (time scaled by Ts, exact rationals):')
    print(co.binv_scaled)
    return 0


def bode_main(argv=None):
    """Write a Fig. 6-style Bode plot of G_c and G_d."""
    p = argparse.ArgumentParser(prog='bode_plot')
    p.add_argument('--out', default='fig6_bode.png')
    args = p.parse_args(argv)
    setup = experiment.paper_setup()
    print(plots.bode(args.out, setup.plant, setup.ts))
    return 0


if __name__ == '__main__':
    raise SystemExit(demo_main())
