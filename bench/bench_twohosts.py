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
The loop across a lossy link: slowdown of lockstep, counts of real time.

The plant alone in one network namespace, the other nodes in another,
joined by a veth with nftables dropping N % of the packets both ways on
the plant's end (``tools/twohosts.py``; needs root).  For each loss rate:

* lockstep, with config/fastdds_lossy_link.xml (10 ms heartbeats): the
  paper's move ``--repeat`` times, ``--runs`` runs, median wall time and
  slowdown against 0 %, and the largest difference from the offline loop;
* lockstep with Fast DDS's default timing (3 s heartbeats): one run of
  the single move (at 20 % loss it takes minutes; ``--no-default`` skips
  it);
* real time for ``--seconds`` with the profile: what the plant and
  feedback count, and what an independent reader of y sees.

    sudo python bench/bench_twohosts.py [--runs 5] [--repeat 1]
        [--seconds 10] [--no-default] [--json [PATH]]

``--json`` records the result (bench/results/twohosts.json; ``-`` prints
the JSON instead).
"""

import argparse
import os
import statistics
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__))), 'tools'))
from common import json_option, machine, report  # noqa: E402
import twohosts  # noqa: E402

LOSSES = (0, 5, 20)


def _lockstep(link, losses, runs, repeat, profile, domain_id):
    rows = {}
    for loss in losses:
        walls, worst, dropped, rtt, veth, missing = [], 0.0, [], [], [], []
        for _ in range(runs):
            r = twohosts.run_across(
                link, tempfile.mkdtemp(prefix='bench_2h_'), domain_id,
                loss=loss, repeat=repeat, profile=profile, timeout=3600.0)
            print(twohosts.describe(r), file=sys.stderr)
            walls.append(r['wall_s'])
            off = twohosts.offline_difference(r)
            worst = max(worst, max(off['difference'].values()))
            missing.append({k: v for k, v in off['missing'].items() if v})
            dropped.append(r['dropped']['in'] + r['dropped']['out'])
            rtt.append(r['round_trip_median_us'])
            veth.append(r['veth']['robot'])
        rows[loss] = {'samples': r['samples'], 'wall_s': walls,
                      'wall_median_s': statistics.median(walls),
                      'offline_difference': worst,
                      'not_in_record': missing,
                      'dropped_packets': dropped,
                      'round_trip_median_us': rtt, 'veth_robot': veth}
    base = rows[losses[0]]['wall_median_s'] if losses[0] == 0 else None
    for row in rows.values():
        row['slowdown'] = row['wall_median_s'] / base if base else None
    return rows


def _realtime(link, losses, seconds, domain_id):
    rows = {}
    for loss in losses:
        r = twohosts.run_across(link, tempfile.mkdtemp(prefix='bench_2h_'),
                                domain_id, loss=loss, realtime=seconds)
        print(twohosts.describe(r), file=sys.stderr)
        plant = r['counted']['/plant_simulator_node']
        fb = r['counted']['/feedback_node']
        rows[loss] = {
            'loss_measured': r['loss_measured'],
            'periods': plant['periods_completed'],
            'periods_without_input': plant['periods_without_input'],
            'plant_missed': plant['missed'],
            'late_inputs': plant['late_inputs'],
            'feedback_missed': fb['missed'],
            'feedback_dropped': fb['dropped'],
            'measurement_gaps': fb['measurement_gaps'],
            'input_phase_p99_ms': float(r['diagnostics'][
                '/plant_simulator_node']['input_phase_p99_ms']),
            'watcher': r['watcher']}
    return rows


def table(res):
    """Return the results as text tables."""
    lines = []
    for key, title in (('tuned', 'lockstep, config/fastdds_lossy_link.xml'),
                       ('default', 'lockstep, Fast DDS default timing')):
        if key not in res:
            continue
        lines.append(title)
        lines.append('loss %  samples  wall median [s]  slowdown  '
                     'max diff vs offline  y->u round trip [us]')
        for loss, r in res[key].items():
            lines.append('%6s %8d %16.2f %9s %20.1e  %s' % (
                loss, r['samples'], r['wall_median_s'],
                '%.2f' % r['slowdown'] if r['slowdown'] else '-',
                r['offline_difference'],
                statistics.median(r['round_trip_median_us'])))
    if 'realtime' in res:
        lines.append('real time (%s s per loss rate)' % res['seconds'])
        lines.append('loss %  measured in/out  periods  without input  '
                     'plant missed  feedback missed  late y (reader)')
        for loss, r in res['realtime'].items():
            lines.append('%6s %7.1f/%-7.1f %8d %14d %13d %16d %16d' % (
                loss, 100 * r['loss_measured']['in'],
                100 * r['loss_measured']['out'], r['periods'],
                r['periods_without_input'], r['plant_missed'],
                r['feedback_missed'], r['watcher']['late']))
    return '\n'.join(lines)


def main(argv=None):
    """Run the three parts; print tables or JSON."""
    p = argparse.ArgumentParser(prog='bench_twohosts')
    p.add_argument('--runs', type=int, default=5)
    p.add_argument('--repeat', type=int, default=1,
                   help='the paper move this many times per lockstep run')
    p.add_argument('--seconds', type=float, default=10.0)
    p.add_argument('--no-default', action='store_true',
                   help='skip the runs with Fast DDS default timing')
    p.add_argument('--domain-id', type=int, default=43)
    json_option(p, 'twohosts')
    args = p.parse_args(argv)
    reason = twohosts.unsupported() or twohosts.ensure_nft()
    if reason:
        print('bench_twohosts: %s' % reason, file=sys.stderr)
        return 2
    res = {'machine': machine(), 'seconds': args.seconds,
           'load_average_start': os.getloadavg()}
    with twohosts.Link() as link:
        res['tuned'] = _lockstep(link, LOSSES, args.runs, args.repeat,
                                 twohosts.PROFILE, args.domain_id)
        if not args.no_default:
            res['default'] = _lockstep(link, LOSSES, 1, 1, None,
                                       args.domain_id)
        res['realtime'] = _realtime(link, (0, 20), args.seconds,
                                    args.domain_id)
    res['load_average_end'] = os.getloadavg()
    report(args.json, res, text)
    return 0


def text(res):
    """Print the machine line and the tables of :func:`main`'s result."""
    print('%s; load average %.1f at the start, %.1f at the end'
          % (res['machine'], res['load_average_start'][0],
             res['load_average_end'][0]))
    print(table(res))


if __name__ == '__main__':
    raise SystemExit(main())
