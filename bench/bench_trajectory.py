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
Exact evaluation of the snap-limited reference, and planning time.

Evaluation at 10^6 sample times; planning per call for one joint (the
paper's move and the planner tests' hard cases, each structure of the
planner) and for 6 joints synchronised.  ``--json [PATH]`` records the
numbers (bench/results/trajectory.json; ``-`` prints the JSON instead).
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, json_option, machine, report  # noqa: E402
from ff_snap_ros.core import trajectory as tr  # noqa: E402

N = 10 ** 6
PAPER = (0.5, 20.0, 2000.0, 4e5)
ISSUE = (10.0, 400.0, 3e4, 3e6)
PLANS = [
    ('paper move 0.05', 0.05, PAPER),
    ('issue p=0.001', 0.001, ISSUE),
    ('issue p=0.02', 0.02, ISSUE),
    ('issue p=0.3', 0.3, ISSUE),
    ('issue p=1', 1.0, ISSUE),
    ('issue p=3', 3.0, ISSUE),
]
SIX = ([0.05, -0.3, 1e-4, 0.02, 0.8, -2.0],
       [PAPER, PAPER, (0.1, 5.0, 100.0, 1e4), ISSUE, ISSUE,
        (2.0, 50.0, 5e3, 1e6)])


#: The fields of an evaluation row and of a planning row.
EVALUATION = ('what', 'ms', 'ns_per_sample')
PLANNING = ('what', 'structure', 'duration_s', 'duration_15_segment_s',
            'ms_per_call')


def evaluation():
    """Rows (name, ms, ns per sample) of the evaluation benchmark."""
    prof = tr.plan(0.05, *PAPER)
    seq2 = tr.plan_sequence([0.05, -0.05], *PAPER, dwell=0.3)
    seq40 = tr.plan_sequence([0.05, -0.05], *PAPER, dwell=0.3, repeat=20)
    multi = tr.plan_joints(8, [0.05, -0.05], *PAPER, dwell=0.3)
    rows = []
    for name, obj in (('one move (Profile)', prof),
                      ('back-and-forth (Sequence, 2 moves)', seq2),
                      ('40 moves (Sequence)', seq40)):
        t = np.linspace(-0.1, obj.duration + 0.1, N)
        med, _ = best_of(lambda: obj.evaluate(t))
        rows.append((name, med * 1e3, med / N * 1e9))
    t = np.linspace(0, multi.duration, N // 8)
    med, _ = best_of(lambda: multi.evaluate(t))
    rows.append(('8 joints x %d times (MultiJointReference)' % (N // 8),
                 med * 1e3, med / N * 1e9))
    return rows


def planning():
    """Rows (name, structure, duration [s], ms per call) of planning."""
    rows = []
    for name, p, b in PLANS:
        prof = tr.plan(p, *b)
        med, _ = best_of(lambda: tr.plan(p, *b), 5, 50)
        old = sum(h for _, h in tr._greedy(p, *b, None, False)[0])
        rows.append((name, prof.structure, prof.duration, old, med * 1e3))
    prof = tr.plan(0.05, *PAPER, ts=5e-3, quantize=True)
    med, _ = best_of(lambda: tr.plan(0.05, *PAPER, ts=5e-3, quantize=True),
                     5, 50)
    old = sum(h for _, h in tr._greedy(0.05, *PAPER, 5e-3, True)[0])
    rows.append(('paper move, quantised (Ts 5 ms)', prof.structure,
                 prof.duration, old, med * 1e3))
    profs = tr.plan_synchronized(*SIX)
    med, _ = best_of(lambda: tr.plan_synchronized(*SIX), 5, 20)
    rows.append(('6 joints synchronised (plan_synchronized)', 'mixed',
                 profs[0].duration, float('nan'), med * 1e3))
    return rows


def main():
    """Print evaluation and planning speed (markdown, or --json)."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(ap, 'trajectory')
    args = ap.parse_args()
    ev, pl = evaluation(), planning()
    report(args.json, {
        'machine': machine(),
        'evaluation': [dict(zip(EVALUATION, r)) for r in ev],
        'planning': [dict(zip(PLANNING, r)) for r in pl]}, text)


def text(res):
    """Print the tables of :func:`main`'s result (markdown)."""
    print('Reference evaluation, %d times, all derivatives (median of 5)  '
          '\n%s\n' % (N, res['machine']))
    print('| what | time [ms] | per sample [ns] |')
    print('|---|---|---|')
    for r in res['evaluation']:
        print('| %s | %.1f | %.1f |' % tuple(r[k] for k in EVALUATION))
    print('\nPlanning (median of 5)\n')
    print('| what | structure | T [s] | 15-segment T [s] | per call [ms] |')
    print('|---|---|---|---|---|')
    for r in res['planning']:
        print('| %s | %s | %.6g | %.6g | %.3f |'
              % tuple(r[k] for k in PLANNING))


if __name__ == '__main__':
    main()
