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
Several resonances: which bases help, by converged ILC.

Plants of the paper's eq. (3) with one, two and three flexible modes (gains
+-1 alternating, zeta = 0.01), the paper's K, move and 5 ms / 250 us grid.
For each plant and basis, theta is where norm-optimal ILC converges on the
plant (``core.ilc.converged``, the exact gradient), and the RMS of e(t) is
set against the free-u_ff lower bound (``core.ilc.lower_bound``) of the
same loop, and against the physical theta (eq. 8's D, generalised to
several modes, for the paper's basis).

What each order needs from the reference (snap-limited: r in C^3, snap
piecewise constant, five columns r .. r''''):

* mr order n reads the state ``[r .. r^(n-1)]`` at frame instants and is
  state-compatible (Definition 5) when r is C^(n-1): n <= 4 here; n = 5
  runs (the snap column exists) but the snap jumps inside frames, so it is
  not state-compatible; n >= 6 needs r^(5), a 6th-order planner.
* bd order n reads positions only: any n, but never state-compatible.
* sampled order n reads column n: n <= 4.

``--json [PATH]`` writes every number with the machine, date, commit and
command (bench/results/modes.json).
"""

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, md_table, write_result  # noqa: E402
from ff_snap_ros.core import experiment  # noqa: E402
from ff_snap_ros.core import ilc  # noqa: E402
from ff_snap_ros.core import loop  # noqa: E402
from ff_snap_ros.core.errors import ConfigurationError  # noqa: E402
from ff_snap_ros.core.plant import ModalModel  # noqa: E402

HZ = 2 * math.pi
PLANTS = {
    '1 mode (paper): 54 Hz': ModalModel(),
    '2 modes: 54, 85 Hz (both below Nyquist)': ModalModel(
        k=(-1.0, 1.0), zeta=(0.01,) * 2, omega=(HZ * 54, HZ * 85)),
    '2 modes: 54, 140 Hz': ModalModel(
        k=(-1.0, 1.0), zeta=(0.01,) * 2, omega=(HZ * 54, HZ * 140)),
    '3 modes: 54, 140, 260 Hz': ModalModel(
        k=(-1.0, 1.0, -1.0), zeta=(0.01,) * 3,
        omega=(HZ * 54, HZ * 140, HZ * 260)),
}
BASES = [('mr', (1, 2)), ('mr', (1, 2, 4)), ('mr', (1, 2, 3, 4)),
         ('mr', (1, 2, 3, 4, 5)), ('bd', (1, 2, 4)), ('bd', (1, 2, 3, 4)),
         ('bd', (1, 2, 3, 4, 5, 6))]


def _rms(result):
    return float(result.summary()['all']['rms'])


def plant_rows(model):
    """Every basis on one plant: RMS e(t), theta, ratio to the bound."""
    setup = experiment.paper_setup(plant=model)
    _, e = ilc.lower_bound(setup)
    bound = float(np.sqrt(np.mean(e ** 2)))
    out = dict(lower_bound=bound, feedback=_rms(loop.run(setup)),
               physical_mr_124=_rms(loop.run_method(setup, 'mr')),
               physical_theta=setup.theta()[0].tolist(), bases={})
    try:
        out['ptc'] = _rms(loop.run_method(setup, 'ptc'))
        out['ptc_note'] = ''
    except ConfigurationError as exc:
        out['ptc'], out['ptc_note'] = float('nan'), str(exc)
    for diff, orders in BASES:
        th, _ = ilc.converged(setup, orders, diff)
        rms = _rms(loop.run_method(setup, diff, theta=th, orders=orders))
        out['bases']['%s %s' % (diff, orders)] = dict(
            rms=rms, theta=th[0].tolist(), ratio=rms / bound)
    return out


def main(argv=None):
    """Print the table (markdown); --json writes it."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'modes')
    args = p.parse_args(argv)
    res = dict(machine=machine(), plants={
        name: plant_rows(model) for name, model in PLANTS.items()})
    print(machine(), '\n')
    names = list(PLANTS)
    head = ['basis (converged ILC)'] + names
    rows = [['feedback only'] + ['%.3g' % res['plants'][n]['feedback']
                                 for n in names],
            ['mr (1, 2, 4), physical theta (eq. 8)'] + [
                '%.3g (%.1fx)' % (res['plants'][n]['physical_mr_124'],
                                  res['plants'][n]['physical_mr_124']
                                  / res['plants'][n]['lower_bound'])
                for n in names]]
    for diff, orders in BASES:
        key = '%s %s' % (diff, orders)
        rows.append([key] + ['%.3g (%.1fx)' % (
            res['plants'][n]['bases'][key]['rms'],
            res['plants'][n]['bases'][key]['ratio']) for n in names])
    rows.append(['PTC (nominal model, no theta)'] + [
        '%.3g (%.1fx)' % (res['plants'][n]['ptc'],
                          res['plants'][n]['ptc']
                          / res['plants'][n]['lower_bound'])
        if res['plants'][n]['ptc'] == res['plants'][n]['ptc']
        else 'refused: not minimum phase' for n in names])
    rows.append(['free u_ff lower bound'] + [
        '%.3g' % res['plants'][n]['lower_bound'] for n in names])
    print('RMS e(t) [rad] (ratio to the free-u_ff lower bound)\n')
    print(md_table(head, rows))
    for n in names:
        if res['plants'][n]['ptc_note']:
            print('\nPTC on %s: %s' % (n, res['plants'][n]['ptc_note']))
    if args.json:
        write_result(args.json, res)


if __name__ == '__main__':
    main()
