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
Cost per sample of the streaming feedforward (the 5 ms hot path).

``--json [PATH]`` records the table (bench/results/feedforward.json; ``-``
prints the JSON instead).
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, json_option, machine, report  # noqa: E402
from ff_snap_ros.core import differentiators as dif  # noqa: E402
from ff_snap_ros.core import feedforward as ffm  # noqa: E402

TS = 5e-3
SAMPLES = 20000


def per_sample(make, joints):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(SAMPLES, joints, 5))

    def run():
        s = make(joints)
        for k in range(SAMPLES):
            s.push(x[k])
    med, _ = best_of(run, repeat=5)
    return med / SAMPLES * 1e6


def main(argv=None):
    """Print the per-sample cost table (markdown); --json records it."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'feedforward')
    args = p.parse_args(argv)
    cases = [
        ('FeedforwardStream mr, orders (1, 2, 4)',
         lambda j: ffm.FeedforwardStream(j, TS, np.ones((j, 3)))),
        ('FeedforwardStream bd, orders (1, 2, 4)',
         lambda j: ffm.FeedforwardStream(j, TS, np.ones((j, 3)),
                                         differentiator='bd')),
        ('FeedforwardStream mr, orders (1, 2, 3, 4)',
         lambda j: ffm.FeedforwardStream(j, TS, np.ones((j, 4)),
                                         (1, 2, 3, 4))),
        ('MrStream n = 4 alone', lambda j: dif.MrStream(4, TS, j)),
        ('BdStream n = 4 alone', lambda j: dif.BdStream(4, TS, j)),
    ]
    rows = [dict(what=name, us_1_joint=per_sample(make, 1),
                 us_8_joints=per_sample(make, 8)) for name, make in cases]
    report(args.json, dict(machine=machine(), samples=SAMPLES, rows=rows),
           text)


def text(res):
    """Print the table of :func:`main`'s result (markdown)."""
    print('Streaming feedforward, cost per control sample (median of 5 runs'
          ' of %d samples)  \n%s\n' % (res['samples'], res['machine']))
    print('| what | 1 joint [us] | 8 joints [us] |')
    print('|---|---|---|')
    for r in res['rows']:
        print('| %s | %.2f | %.2f |' % (r['what'], r['us_1_joint'],
                                        r['us_8_joints']))


if __name__ == '__main__':
    main()
