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

"""Exact evaluation of the snap-limited reference at 10^6 sample times."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, machine  # noqa: E402
from ff_snap_ros.core import trajectory as tr  # noqa: E402

N = 10 ** 6


def main():
    """Print evaluation and planning speed (markdown)."""
    print('Reference evaluation, %d times, all derivatives (median of 5)  '
          '\n%s\n' % (N, machine()))
    print('| what | time [ms] | per sample [ns] |')
    print('|---|---|---|')
    prof = tr.plan(0.05, 0.5, 20.0, 2000.0, 4e5)
    seq2 = tr.plan_sequence([0.05, -0.05], 0.5, 20.0, 2000.0, 4e5,
                            dwell=0.3)
    seq40 = tr.plan_sequence([0.05, -0.05], 0.5, 20.0, 2000.0, 4e5,
                             dwell=0.3, repeat=20)
    multi = tr.plan_joints(8, [0.05, -0.05], 0.5, 20.0, 2000.0, 4e5,
                           dwell=0.3)
    for name, obj in (('one move (Profile)', prof),
                      ('back-and-forth (Sequence, 2 moves)', seq2),
                      ('40 moves (Sequence)', seq40)):
        t = np.linspace(-0.1, obj.duration + 0.1, N)
        med, _ = best_of(lambda: obj.evaluate(t))
        print('| %s | %.1f | %.1f |' % (name, med * 1e3, med / N * 1e9))
    t = np.linspace(0, multi.duration, N // 8)
    med, _ = best_of(lambda: multi.evaluate(t))
    print('| 8 joints x %d times (MultiJointReference) | %.1f | %.1f |'
          % (N // 8, med * 1e3, med / N * 1e9))
    med, _ = best_of(lambda: tr.plan(0.05, 0.5, 20.0, 2000.0, 4e5), 5, 200)
    print('| planning one move (plan) | %.3f | - |' % (med * 1e3))


if __name__ == '__main__':
    main()
