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
Offline plant simulation and closed loop: simulated s per wall s.

``--json [PATH]`` records the table (bench/results/plant.json; ``-``
prints the JSON instead).
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from common import best_of, json_option, machine, report  # noqa: E402
from ff_snap_ros.core import experiment  # noqa: E402
from ff_snap_ros.core import loop  # noqa: E402
from ff_snap_ros.core import plant as pl  # noqa: E402

STEPS = 20000


def main(argv=None):
    """Print simulated seconds per wall second (markdown); --json too."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'plant')
    args = p.parse_args(argv)
    rows = []
    for name, opts in (('plant step, 20 substeps (exact ZOH)',
                        pl.PlantOptions()),
                       ('plant step with Coulomb friction (substep loop)',
                        pl.PlantOptions(coulomb=0.01))):
        sim = pl.PlantSimulator(pl.ModalModel(), 5e-3, 20, opts)

        def run(sim=sim):
            for _ in range(STEPS):
                sim.step(0.01)
        med, _ = best_of(run)
        rows.append(dict(what=name, sim_s_per_wall_s=STEPS * 5e-3 / med))
    setup = experiment.paper_setup(move=dict(repeat=5))
    for method in ('bd', 'mr'):
        med, _ = best_of(lambda: loop.run_method(setup, method), 3)
        rows.append(dict(
            what='offline closed loop (%s, plant + K + feedforward + e(t))'
            % method, sim_s_per_wall_s=setup.samples * setup.ts / med))
    report(args.json, dict(machine=machine(), rows=rows), text)


def text(res):
    """Print the table of :func:`main`'s result (markdown)."""
    print('Offline simulation (no ROS), simulated s per wall s (median of '
          '5)  \n%s\n' % res['machine'])
    print('| what | sim s / wall s |')
    print('|---|---|')
    for r in res['rows']:
        print('| %s | %.0f |' % (r['what'], r['sim_s_per_wall_s']))


if __name__ == '__main__':
    main()
