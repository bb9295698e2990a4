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
Planning time per runtime goal (core.goals.plan_goal), as trajectory_node does it.

Cases: 1 and 6 joints; a goal from rest, and a goal that preempts a move
in progress at several instants of it (each candidate method appears).
Random targets (seeded) with the paper's bounds.  Prints the median,
p99 and max per case, and which preemption methods were chosen;
``--json [PATH]`` records them (bench/results/goals.json; ``-`` prints
the JSON instead).  The target is <= 2 ms per goal, so that a
goal planned right after a tick never delays the next 5 ms sample.

Each goal is planned once, on a reference just planned (as the node
does).  Times are wall clock (``time.perf_counter``); the ``cpu_``
figures are this thread's CPU time (``time.thread_time``), which leaves
out the time other processes take the core from the planner: on a
shared machine they tell the planner's own cost.
"""

import argparse
import collections
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, report  # noqa: E402
from ff_snap_ros.core import goals as gl  # noqa: E402
from ff_snap_ros.core import paper  # noqa: E402
from ff_snap_ros.core import trajectory as tr  # noqa: E402

BOUNDS = tuple(paper.MOVE[k] for k in 'vajd')


def case(n_joints, preempt, goals, rng):
    """Time ``goals`` plans; return (wall times [s], CPU times [s], methods)."""
    times, cpu, methods = [], [], collections.Counter()
    for _ in range(goals):
        base = tr.plan_joints(n_joints, [0.0], *BOUNDS)
        ref = gl.GoalReference(base)
        first = gl.Goal(rng.uniform(-0.2, 0.2, (1, n_joints)), [0.0])
        t_s = 0.0
        if preempt:
            plan = gl.plan_goal(ref, first, 0.0, BOUNDS)
            ref = plan.reference
            t_s = rng.uniform(0.0, plan.end)
        goal = gl.Goal(rng.uniform(-0.2, 0.2, (1, n_joints)), [0.0])
        c0, t0 = time.thread_time(), time.perf_counter()
        plan = gl.plan_goal(ref, goal, t_s, BOUNDS)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        methods[plan.method] += 1
    return np.array(times), np.array(cpu), dict(methods)


def main(argv=None):
    """Run the cases and print the table (or JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--goals', type=int, default=300)
    ap.add_argument('--seed', type=int, default=1)
    json_option(ap, 'goals')
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rows = []
    for n_joints in (1, 6):
        for preempt in (False, True):
            times, cpu, methods = case(n_joints, preempt, args.goals, rng)
            ms, cms = times * 1e3, cpu * 1e3
            rows.append(dict(joints=n_joints, preempt=preempt,
                             goals=args.goals,
                             median_ms=float(np.median(ms)),
                             p99_ms=float(np.percentile(ms, 99)),
                             max_ms=float(ms.max()),
                             cpu_median_ms=float(np.median(cms)),
                             cpu_p99_ms=float(np.percentile(cms, 99)),
                             cpu_max_ms=float(cms.max()), methods=methods))
    out = dict(machine=machine(), bounds=BOUNDS, target_ms=2.0, rows=rows)
    report(args.json, out, text)
    return 0


def text(out):
    """Print the table of :func:`main`'s result."""
    print(out['machine'])
    print('%-7s %-8s %9s %8s %8s %8s %8s  %s'
          % ('joints', 'preempt', 'median_ms', 'p99_ms', 'max_ms',
             'cpu_p99', 'cpu_max', 'methods'))
    for r in out['rows']:
        print('%-7d %-8s %9.3f %8.3f %8.3f %8.3f %8.3f  %s'
              % (r['joints'], r['preempt'], r['median_ms'], r['p99_ms'],
                 r['max_ms'], r['cpu_p99_ms'], r['cpu_max_ms'],
                 r['methods']))


if __name__ == '__main__':
    raise SystemExit(main())
