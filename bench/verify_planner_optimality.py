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
Sweep: check that no feasible profile is shorter than the planner's.

For random rest-to-rest cases (distance 1e-6..10, each bound over four
decades) the independent LP of ``test/snap_lp.py`` (piecewise-constant
snap, bisection on T, certified feasible at every instant) gives an upper
bound ``T_lp`` on the optimum; the planner must satisfy
``T_plan <= T_lp (1 + 0.005)``.  ``gap = T_plan / T_lp - 1`` > 0 means the
LP found a shorter profile.  Also reports the 15-segment duration.

Usage: ``python bench/verify_planner_optimality.py --cases 1000 --json``
(2 worker processes by default; about 1 s per case and process), which
records every case (bench/results/planner-optimality.json; ``--json -``
prints the JSON instead of the summary).
"""

import argparse
import multiprocessing
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'test'))
sys.path.insert(0, os.path.join(HERE, '..'))
from common import json_option, machine, report  # noqa: E402
from ff_snap_ros.core import trajectory as tr  # noqa: E402
from snap_lp import min_time  # noqa: E402

TOL = 0.005


def cases(n, seed):
    """Seeded random cases ``(p, (v, a, j, d))``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = 10 ** rng.uniform(-6, 1)
        out.append((p, (10 ** rng.uniform(-1, 3), 10 ** rng.uniform(1, 5),
                        10 ** rng.uniform(2, 6), 10 ** rng.uniform(4, 8))))
    return out


def one(case, n=150, rtol=1e-4):
    """Plan one case and bound its optimum with the LP."""
    p, bounds = case
    t0 = time.perf_counter()
    prof = tr.plan(p, *bounds)
    t_plan = time.perf_counter() - t0
    knee = 1.0
    if prof.structure in ('plateau', '15-segment'):
        knee = min(1.0, 1 - max(prof.durations) / prof.duration + 0.05)
    t0 = time.perf_counter()
    t_lp, t_grid, lam = min_time(p, *bounds, prof.duration, n=n,
                                 knee=knee, rtol=rtol)
    old = sum(h for _, h in tr._greedy(p, *bounds, None, False)[0])
    return {'p': p, 'bounds': list(bounds), 'structure': prof.structure,
            'T_plan': prof.duration, 'T_lp': t_lp, 'lam': lam,
            'T_15_segment': old, 'gap': prof.duration / t_lp - 1,
            'plan_ms': t_plan * 1e3,
            'lp_s': time.perf_counter() - t0}


def main():
    """Run the sweep; print a summary (markdown); --json records every case."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--cases', type=int, default=100)
    ap.add_argument('--seed', type=int, default=2026)
    ap.add_argument('--jobs', type=int, default=2)
    json_option(ap, 'planner-optimality')
    args = ap.parse_args()
    todo = cases(args.cases, args.seed)
    t0 = time.time()
    with multiprocessing.Pool(args.jobs) as pool:
        rows = pool.map(one, todo, chunksize=1)
    gaps = np.array([r['gap'] for r in rows])
    worst = rows[int(np.argmax(gaps))]
    by = {}
    for r in rows:
        by.setdefault(r['structure'], []).append(r['gap'])
    summary = {
        'cases': len(rows), 'seed': args.seed,
        'tolerance': TOL, 'failures': int(np.sum(gaps > TOL)),
        'max_gap': float(gaps.max()), 'worst_case': worst,
        'cases_lp_shorter': int(np.sum(gaps > 0)),
        'by_structure': {k: {'cases': len(v), 'max_gap': float(max(v))}
                         for k, v in sorted(by.items())},
        'median_plan_ms': float(np.median([r['plan_ms'] for r in rows])),
        'max_plan_ms': float(max(r['plan_ms'] for r in rows)),
        'gain_vs_15_segment_max': float(max(
            r['T_15_segment'] / r['T_plan'] - 1 for r in rows)),
        'wall_s': time.time() - t0,
    }
    report(args.json, {'machine': machine(), 'summary': summary,
                       'rows': rows}, text)
    if not args.json:
        sys.exit(1 if summary['failures'] else 0)


def text(res):
    """Print the summary of :func:`main`'s result (markdown)."""
    summary, worst = res['summary'], res['summary']['worst_case']
    print('Planner vs independent LP, %d cases (seed %d)  \n%s\n'
          % (summary['cases'], summary['seed'], res['machine']))
    print('| structure | cases | max gap T_plan/T_lp - 1 |')
    print('|---|---|---|')
    for k, v in summary['by_structure'].items():
        print('| %s | %d | %+.2e |' % (k, v['cases'], v['max_gap']))
    print('\nfailures (gap > %.1f %%): %d; LP shorter in %d cases; '
          'worst %+.3e (%s, p=%.3g)' % (
              100 * TOL, summary['failures'], summary['cases_lp_shorter'],
              summary['max_gap'], worst['structure'], worst['p']))


if __name__ == '__main__':
    main()
