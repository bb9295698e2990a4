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
Task flexibility through the ROS loop: ``make flex``.

theta learned by ILC over ROS on the paper's move, applied unchanged to
the unseen moves of ``core.transfer.move_family`` through the ROS loop,
beside each move's own optimum (ILC converged on it, run through ROS) and
its free-u_ff lower bound; PTC on every move.  Methods bd, mr and sampled
half a sample later, basis (1, 2, 4) (``ff_snap_ros.apps.flex``).  Prints one
markdown table per method, writes one PNG per method into ``--out``, and
with ``--json [PATH]`` every number with the machine, date, commit and
command (bench/results/flex-ros.json).
"""

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, md_table, write_result  # noqa: E402
from ff_snap_ros.apps import flex  # noqa: E402
from ff_snap_ros.core import experiment  # noqa: E402
from ff_snap_ros.core import transfer  # noqa: E402

METHODS = ('bd', 'mr', 'sampled_half')


def _ratio(r):
    if math.isnan(r['own']):
        return 'n/a (*)'
    return '%.2f' % (r['transferred'] / r['own'])


def _runs(res, trials):
    """Return how many runs went through the ROS loop."""
    n = 0
    for v in res.values():
        n += sum(1 + (v['theta'] is not None and not math.isnan(r['own']))
                 for r in v['rows'])
        n += trials if v['theta'] is not None else 0
    return n


def main(argv=None):
    """Run the family over ROS; print the tables; write PNGs (and JSON)."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'flex-ros')
    p.add_argument('--out', default='out/flex',
                   help='run files and PNGs (default: %(default)s)')
    p.add_argument('--trials', type=int, default=2,
                   help='ILC trials over ROS on the paper move')
    p.add_argument('--processes', action='store_true')
    p.add_argument('--domain-id', type=int, default=None)
    args = p.parse_args(argv)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    setup = experiment.paper_setup()
    family = transfer.move_family(setup)
    print(machine())
    t0 = time.time()
    res = flex.over_ros(setup, family, METHODS + ('ptc',),
                        trials=args.trials, out=out,
                        processes=args.processes, domain_id=args.domain_id)
    wall = time.time() - t0
    ptc = res['ptc']
    worst = max(r['ros_vs_offline'] for v in res.values() for r in v['rows'])
    for name in METHODS:
        v = res[name]
        print('\n### %s: theta learned over ROS on the paper\'s move = %s'
              ' (offline converged: %s)\n'
              % (name, ', '.join('%.5g' % t for t in v['theta']),
                 ', '.join('%.5g' % t for t in v['theta_offline'])))
        print(md_table(
            ['move', 'samples', 'transferred', 'own optimum',
             'transferred / own', 'PTC', 'lower bound'],
            [[r['name'], r['samples'], '%.2e' % r['transferred'],
              '%.2e' % r['own'], _ratio(r), '%.2e' % q['transferred'],
              '%.2e' % r['lower_bound']]
             for r, q in zip(v['rows'], ptc['rows'])]))
        notes = sorted({r['note'] for r in v['rows'] if r['note']})
        for note in notes:
            print('\n(*) no own optimum: %s' % note)
        flex.plot(os.path.join(out, 'flex_%s.png' % name), v, ptc)
    print('\nEvery run through the ROS loop; ROS vs offline loop, same theta:'
          ' largest relative difference of all metrics %.1e.  %d runs in '
          '%.0f s.  Plots: %s/flex_<method>.png'
          % (worst, _runs(res, args.trials), wall, args.out))
    if args.json:
        write_result(args.json, dict(
            wall_s=wall, ros_vs_offline=worst,
            trials=args.trials, methods=res))


if __name__ == '__main__':
    main()
