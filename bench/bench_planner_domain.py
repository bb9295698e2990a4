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
Sweep the planner's whole domain: random bound sets, every ratio.

``--count`` random cases (distance and each bound log-uniform over 1e-12
.. 1e12, a quarter of them quantised to a random ``ts``) are planned and
checked independently (``test/planner_domain.py``): each plan keeps every
bound and ends at rest at the distance, or is refused with a
ConfigurationError, whose reasons are counted.  As many goal cases (a
goal from rest, then one that preempts it at a random instant, against
random bounds) are planned and checked the same way (GoalRejected for a
refusal).  ``--wide`` more plans with magnitudes over the whole
``trajectory.DOMAIN``, 1e-100 .. 1e100 (beyond it, every input is
refused: ``test_planner_domain.py`` checks that over 1e-300 .. 1e300).  Every
``--lp-every``-th plan is also bounded by the independent LP of
``test/snap_lp.py`` where the LP can be solved: ``T_plan <= 1.005 T_lp``.

Usage: ``python bench/bench_planner_domain.py --count 100000 --json``
(writes ``bench/results/planner-domain.json``: machine, date, commit,
command, counts, times).  Exit status 1 if any case failed.
"""

import argparse
import collections
import datetime
import json
import math
import os
import re
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'test'))
sys.path.insert(0, os.path.join(HERE, '..'))
from common import machine  # noqa: E402
from ff_snap_ros.core import trajectory as tr  # noqa: E402
import planner_domain as pd  # noqa: E402

RESULT = os.path.join(HERE, 'results', 'planner-domain.json')


def reason_key(text):
    """Return a refusal's reason with its numbers blanked (to count kinds)."""
    return re.sub(r'[-+]?(\d+\.?\d*|\.\d+)(e[-+]?\d+)?', '#', text)[:120]


class Tally:
    """Outcomes of one sweep: counts, refusal reasons, failures, times."""

    def __init__(self):
        self.outcomes = collections.Counter()
        self.reasons = collections.Counter()
        self.failures = []
        self.times = []

    def run(self, fn, *args):
        """Run one case; record its outcome."""
        try:
            kind, what, seconds = fn(*args)
        except pd.DomainFailure as exc:
            self.outcomes['failed'] += 1
            self.failures.append({'kind': exc.kind, 'case': repr(exc.case),
                                  'detail': str(exc.detail)[:400]})
            return None
        self.times.append(seconds)
        if kind == 'planned':
            self.outcomes['planned'] += 1
            self.outcomes['planned: ' + what] += 1
        else:
            self.outcomes['refused'] += 1
            self.reasons[reason_key(what)] += 1
        return kind

    def summary(self, wall):
        """Return the sweep's figures as a dict."""
        t = np.array(self.times) * 1e3
        return {
            'cases': sum(self.outcomes[k] for k in
                         ('planned', 'refused', 'failed')),
            'outcomes': dict(sorted(self.outcomes.items())),
            'refusal_reasons': dict(self.reasons.most_common()),
            'failures': self.failures[:50],
            'wall_s': wall,
            'median_ms': float(np.median(t)) if len(t) else None,
            'max_ms': float(t.max()) if len(t) else None,
        }


def sweep_plans(count, seed, lp_every, decades=pd.DECADES):
    """Plan ``count`` random cases; LP-check every ``lp_every``-th one."""
    rng = np.random.default_rng(seed)
    tally, gaps, unsolved = Tally(), [], 0
    old = pd.DECADES
    pd.DECADES = decades
    t0 = time.time()
    try:
        for i in range(count):
            p, bounds, ts = pd.random_case(rng)
            planned = tally.run(pd.plan_case, p, bounds, ts)
            if lp_every and planned == 'planned' and i % lp_every == 0 \
                    and ts is None:
                gap = pd.lp_gap(p, bounds, tr.plan(p, *bounds))
                if gap is None:
                    unsolved += 1
                else:
                    gaps.append((gap, p, bounds))
    finally:
        pd.DECADES = old
    out = tally.summary(time.time() - t0)
    if lp_every:
        worst = max(gaps, default=None)
        out['lp'] = {
            'checked': len(gaps) + unsolved, 'solved': len(gaps),
            'unsolved': unsolved, 'tolerance': pd.LP_TOLERANCE,
            'beyond_tolerance': int(sum(g > pd.LP_TOLERANCE for g, _, _ in gaps)),
            'max_gap': float(worst[0]) if worst else None,
            'worst_case': repr(worst[1:]) if worst else None}
    return out


def sweep_goals(count, seed):
    """Plan ``count`` random goal cases (a goal, then a preempting one)."""
    rng = np.random.default_rng(seed)
    tally = Tally()
    t0 = time.time()
    for _ in range(count):
        tally.run(pd.goal_run, pd.random_goal_case(rng))
    return tally.summary(time.time() - t0)


def commit():
    """Return the commit checked out here (``-dirty`` with local changes)."""
    def git(*args):
        return subprocess.run(['git', '-C', HERE] + list(args),
                              capture_output=True, text=True).stdout.strip()
    head = git('rev-parse', 'HEAD') or 'unknown'
    return head + ('-dirty' if git('status', '--porcelain', '--', '.',
                                   '../ff_snap_ros', '../test') else '')


def main():
    """Run the sweeps; print a summary, write the JSON with ``--json``."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--count', type=int, default=100000,
                    help='plan cases, and as many goal cases')
    ap.add_argument('--seed', type=int, default=2026)
    ap.add_argument('--wide', type=int, default=20000,
                    help='plan cases with magnitudes over 1e-100 .. 1e100')
    ap.add_argument('--lp-every', type=int, default=500,
                    help='LP-check every n-th plan (0: none)')
    ap.add_argument('--json', nargs='?', const=RESULT, default=None,
                    help='write the results (default %s)' % RESULT)
    args = ap.parse_args()
    t0 = time.time()
    result = {
        'machine': machine(),
        'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'commit': commit(),
        'command': ' '.join(['python'] + sys.argv),
        'seed': args.seed,
        'decades': list(pd.DECADES),
        'domain': list(tr.DOMAIN),
        'plans': sweep_plans(args.count, args.seed, args.lp_every),
        'goals': sweep_goals(args.count, args.seed + 1),
        'wide': sweep_plans(args.wide, args.seed + 2, 0, tuple(
            math.log10(m) for m in tr.DOMAIN)),
    }
    result['wall_s'] = time.time() - t0
    for part in ('plans', 'goals', 'wide'):
        r = result[part]
        print('%-5s %7d cases in %6.1f s: %s' % (
            part, r['cases'], r['wall_s'], ', '.join(
                '%s %d' % kv for kv in r['outcomes'].items())))
        for reason, n in list(r['refusal_reasons'].items())[:8]:
            print('        refused %6d: %s' % (n, reason))
    lp = result['plans'].get('lp')
    if lp:
        print('LP: %d checked, %d solved, max gap %s, beyond %.1f %%: %d'
              % (lp['checked'], lp['solved'], lp['max_gap'],
                 100 * lp['tolerance'], lp['beyond_tolerance']))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)),
                    exist_ok=True)
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=1)
        print('wrote', args.json)
    failed = sum(result[k]['outcomes'].get('failed', 0)
                 for k in ('plans', 'goals', 'wide'))
    sys.exit(1 if failed or (lp and lp['beyond_tolerance']) else 0)


if __name__ == '__main__':
    main()
