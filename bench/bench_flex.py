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
Task flexibility offline (its ROS run is bench_flex_ros.py).

theta learned by converged ILC on the paper's move, applied unchanged to
the unseen moves of ``core.transfer.move_family``; beside each move's own
optimum and its free-u_ff lower bound.  Methods bd, mr and sampled half a
sample later, basis (1, 2, 4).  ``--json [PATH]`` writes every number
with the machine, date, commit and command (bench/results/flex.json).
"""

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, md_table, write_result  # noqa: E402
from ff_snap_ros.core import experiment  # noqa: E402
from ff_snap_ros.core import loop  # noqa: E402
from ff_snap_ros.core import transfer  # noqa: E402

METHODS = ('bd', 'mr', 'sampled_half')


def main(argv=None):
    """Print one table per method (markdown); --json writes them."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'flex')
    args = p.parse_args(argv)
    setup = experiment.paper_setup()
    family = transfer.move_family(setup)
    res = dict(machine=machine(), methods={})
    print(machine())
    for method in METHODS:
        theta, rows = transfer.transfer(setup, family, method)
        res['methods'][method] = dict(theta=theta.tolist(), rows=rows)
        print('\n### %s: theta learned on the paper\'s move = %s\n'
              % (method, ', '.join('%.4g' % v for v in theta)))
        print(md_table(
            ['move', 'samples', 'transferred', 'own optimum',
             'transferred / own', 'lower bound'],
            [[r['name'], r['samples'], r['transferred'], r['own'],
              '%.2f' % (r['transferred'] / r['own'])
              if not math.isnan(r['own']) else 'n/a (%s)' % r['note'],
              r['lower_bound']] for r in rows]))
    rows = []
    for name, member in family:
        rows.append([name, member.samples, float(loop.run_method(
            member, 'ptc').summary()['all']['rms'])])
    res['ptc'] = rows
    print('\n### ptc (the nominal model, no theta to transfer)\n')
    print(md_table(['move', 'samples', 'RMS e(t)'], rows))
    if args.json:
        write_result(args.json, res)


if __name__ == '__main__':
    main()
