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
The cost curve of the lockstep ROS loop: speed against joints and run length.

Simulated seconds per wall second (``rt_factor``) of the five-node loop
(mr, the default compact fine-grid layout) for 1, 2, 6 and 16 joints (the
paper move twice) and for 1, 10 and 100 s of motion (one joint), in one
process and as one process per node, each beside the offline loop on the
same setup.  The 100 s run also gives the speed per tenth of the run: it
must stay flat (no O(run) work per sample).  ``--json [PATH]`` writes
every number with the machine, date, commit and command
(bench/results/cost-curve.json); ``--png PATH`` draws the two curves.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from bench_loop import offline, run  # noqa: E402
from common import json_option, machine, md_table, write_result  # noqa: E402
from ff_snap_ros.core import experiment  # noqa: E402

JOINTS = (1, 2, 6, 16)
#: Repeats of the paper move (0.93 s each): about 1, 10 and 100 s.
LENGTHS = (1, 11, 108)


def tenths(setup, domain):
    """Speed per tenth of one in-process run (flatness); a list."""
    marks = []
    run(setup, False, domain, progress=lambda n, total: marks.append(
        (time.perf_counter(), n)))
    out = []
    step = setup.samples / 10
    for i in range(1, 10):
        a = [m for m in marks if m[1] >= (i - 1) * step]
        c = [m for m in marks if m[1] >= i * step]
        if a and c and c[0][0] > a[0][0]:
            out.append((c[0][1] - a[0][1]) * setup.ts / (c[0][0] - a[0][0]))
    return out


def point(setup, domain):
    """One configuration: offline, in one process, as processes."""
    off = offline(setup, repeat=1)
    inp = run(setup, False, domain)['rt_factor']
    proc = run(setup, True, domain + 1)['rt_factor']
    return dict(samples=setup.samples, simulated_s=setup.samples * setup.ts,
                offline_rt_factor=off, in_process_rt_factor=inp,
                processes_rt_factor=proc, in_process_over_offline=inp / off,
                processes_over_offline=proc / off)


def plot(path, res):
    """Draw speed against joints and against run length (PNG)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, xs, xlabel in (
            (axes[0], 'joints', JOINTS, 'joints (paper move x2)'),
            (axes[1], 'length', None, 'simulated motion [s] (1 joint)')):
        rows = res[key]
        x = xs if xs else [r['simulated_s'] for r in rows]
        for name, style in (('offline', 'k--'), ('in_process', 'C0o-'),
                            ('processes', 'C1s-')):
            ax.loglog(x, [r['%s_rt_factor' % name] for r in rows], style,
                      label=name.replace('_', ' '))
        ax.axhline(1.0, color='0.7', lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel('simulated s / wall s')
        ax.grid(True, which='both', alpha=0.3)
    axes[0].legend()
    fig.suptitle('Lockstep loop cost curve (mr, compact layout) - %s'
                 % res['machine'], fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    """Measure both curves; print markdown; --json and --png write them."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'cost-curve')
    p.add_argument('--png', help='draw the curves here')
    args = p.parse_args(argv)
    res = dict(machine=machine(), joints=[], length=[])
    for i, j in enumerate(JOINTS):
        setup = experiment.paper_setup(n_joints=j, move=dict(repeat=2))
        res['joints'].append(dict(joints=j, **point(setup, 160 + 2 * i)))
    for i, rep in enumerate(LENGTHS):
        setup = experiment.paper_setup(move=dict(repeat=rep))
        res['length'].append(dict(joints=1, **point(setup, 170 + 2 * i)))
    res['tenths_of_100_s'] = tenths(experiment.paper_setup(
        move=dict(repeat=LENGTHS[-1])), 178)
    print(res['machine'])
    for key, label in (('joints', 'joints'), ('length', 'simulated s')):
        print()
        print(md_table(
            [label, 'samples', 'offline', 'one process', 'processes',
             'one process / offline', 'processes / offline'],
            [[r['joints'] if key == 'joints' else '%.1f' % r['simulated_s'],
              r['samples'], '%.1f' % r['offline_rt_factor'],
              '%.2f' % r['in_process_rt_factor'],
              '%.2f' % r['processes_rt_factor'],
              '1/%.1f' % (1 / r['in_process_over_offline']),
              '1/%.1f' % (1 / r['processes_over_offline'])]
             for r in res[key]]))
    t = res['tenths_of_100_s']
    print('\nSpeed per tenth of the 100 s run (one process): %s'
          % ', '.join('%.2f' % v for v in t))
    if args.json:
        write_result(args.json, res)
    if args.png:
        plot(args.png, res)


if __name__ == '__main__':
    main()
