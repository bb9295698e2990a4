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
Real-time plant: us per fine point per joint, closed forms vs expm per dt.

Each simulated period has one input arriving ``PHASE`` after the sample
instant and one sample tick, as in the real-time node.  ``new`` is
:class:`RealtimePlant` (input, tick, completed); ``old`` is what the node's
``_rt_propagate`` does today: ``output_after`` and ``propagate`` of
:class:`PlantSimulator` with a new dt per fine point, i.e. one uncached
matrix exponential each.  ``--json [PATH]`` records the table
(bench/results/realtime-plant.json; ``-`` prints the JSON instead).
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, json_option, machine, report  # noqa: E402
from ff_snap_ros.core import plant as pl  # noqa: E402
from ff_snap_ros.core import realtime as rt  # noqa: E402

TS_NS = 5_000_000
SUBSTEPS = 20
PHASE = 312_345            # input arrival after k Ts [ns]
PERIODS_NEW = 400
PERIODS_OLD = 10


def plants(joints):
    """Paper model, joints with different scales (as the node builds)."""
    return pl.joint_plants(
        pl.ModalModel(viscous=0.002), joints, TS_NS / 1e9, SUBSTEPS,
        mass_scale=np.linspace(1.0, 2.0, joints).tolist(),
        frequency_scale=np.linspace(1.0, 0.7, joints).tolist())


def new_per_point(joints):
    """Return [us] per fine point per joint of RealtimePlant (median)."""
    plant = rt.RealtimePlant(plants(joints))
    u = np.full(joints, 0.01)
    state = {'k': 0}

    def run():
        k0 = state['k']
        for k in range(k0, k0 + PERIODS_NEW):
            plant.tick(k * TS_NS + 1000)
            plant.completed()
            plant.input(k * TS_NS + PHASE, u)
        state['k'] = k0 + PERIODS_NEW
    med, _ = best_of(run)
    return med / (PERIODS_NEW * SUBSTEPS * joints) * 1e6


def old_per_point(joints):
    """Return [us] per fine point per joint of expm per dt (median)."""
    sims = plants(joints).sims
    h_ns = TS_NS // SUBSTEPS
    state = {'t': 0, 'u': 0.01}

    def propagate(t_ns):
        # The node's _rt_propagate: a new dt for every fine point.
        t = state['t']
        g = -(-t // h_ns) * h_ns
        while g < t_ns:
            for s in sims:
                s.output_after((g - t) * 1e-9, state['u'])
            g += h_ns
        for s in sims:
            s.propagate((t_ns - t) * 1e-9, state['u'])
        state['t'] = t_ns

    def run():
        k0 = state['t'] // TS_NS + 1
        for k in range(k0, k0 + PERIODS_OLD):
            propagate(k * TS_NS)
            # A phase that never repeats, so the dt cache never hits.
            propagate(k * TS_NS + PHASE + k)
    med, _ = best_of(run, 3)
    return med / (PERIODS_OLD * SUBSTEPS * joints) * 1e6


def main(argv=None):
    """Print the benchmark (markdown); --json records it."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'realtime-plant')
    args = p.parse_args(argv)
    rows = []
    for joints in (1, 6):
        new, old = new_per_point(joints), old_per_point(joints)
        rows.append(dict(joints=joints, new_us=new, old_us=old,
                         speedup=old / new))
    result = dict(machine=machine(), ts_ns=TS_NS, substeps=SUBSTEPS,
                  target_us=10.0, rows=rows)
    report(args.json, result, text)


def text(result):
    """Print the table of :func:`main`'s result (markdown)."""
    print('Real-time plant, us per fine point per joint (median of 5; '
          'Ts = 5 ms, %d substeps, one input per period)  \n%s\n'
          % (SUBSTEPS, result['machine']))
    print('| joints | closed forms (RealtimePlant) | expm per dt (today) | '
          'speed-up |')
    print('|---|---|---|---|')
    for r in result['rows']:
        print('| %d | %.2f | %.0f | %.0fx |' % (r['joints'], r['new_us'],
                                                r['old_us'], r['speedup']))


if __name__ == '__main__':
    main()
