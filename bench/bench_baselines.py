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
Baselines: PTC under model mismatch, Ruckig's jerk limits.

PTC beside mr under model mismatch; Ruckig's jerk-limited reference
against the snap-limited one ("why snap?").

Offline loop (``core.loop``, the pipeline the ROS loop reproduces to
1e-9), the paper's setup.  Every table also gives the free-u_ff lower
bound (``core.ilc.lower_bound``: one free feedforward value per sample)
of the loop it is about.  ``--json [PATH]`` writes every number
with the machine, date, commit and command (bench/results/baselines.json).

1. The demo's comparison, offline (PTC is its last row), and the
   paper's qualitative claim per phase: acceleration phases (rigid body)
   and after the moves (residual vibration of the resonance).
2. Sensitivity to model mismatch: the true plant with +20 % mass, -10 %
   resonance frequency and both, the nominal model unchanged.  mr and bd
   with the nominal physical theta and with theta re-learned by ILC on
   the mismatched plant (converged, ``core.ilc.converged``); PTC from the
   nominal model (it has nothing to re-learn).
3. Jerk-limited (Ruckig, same moves, same move time, same v, a, j) with
   acceleration feedforward vs snap-limited with acceleration and snap.
"""

import argparse
import dataclasses
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import error_figures, json_option, machine, md_table  # noqa: E402
from common import write_result  # noqa: E402
from ff_snap_ros.core import baselines  # noqa: E402
from ff_snap_ros.core import experiment  # noqa: E402
from ff_snap_ros.core import ilc  # noqa: E402
from ff_snap_ros.core import loop  # noqa: E402
from ff_snap_ros.core import methods  # noqa: E402

ORDERS = (1, 2, 4)


def _lb(setup, plant='true', reference=None):
    _, e = ilc.lower_bound(setup, plant=plant, reference=reference)
    return float(np.sqrt(np.mean(e ** 2)))


def demo_table(setup):
    """Every method of the offline table (methods.METHODS)."""
    rows = {}
    for name in methods.NAMES:
        rows[name] = error_figures(loop.run_method(setup, name))
    rows['lower_bound'] = {'rms': _lb(setup)}
    return rows


def claims_table(setup):
    """
    Return the paper's qualitative claims as numbers, per phase.

    Rigid body: RMS e(t) while r'' != 0 (the acceleration phases).
    Resonance: RMS and max e(t) at rest after the moves (the residual
    vibration), and the share of it the snap basis removes.  bd and mr,
    with and without the snap basis, physical and converged-ILC theta.
    """
    rows = []
    for orders in ((1, 2), (1, 2, 4)):
        for name in ('bd', 'mr'):
            for theta in ('physical', 'ILC'):
                th = None
                if theta == 'ILC':
                    th, _ = ilc.converged(setup, orders, name)
                fig = error_figures(loop.run_method(
                    setup, name, theta=th, orders=orders))
                rows.append(dict(differentiator=name, orders=list(orders),
                                 theta=theta, **fig))
    return rows


def mismatch_table(setup):
    """RMS e(t) per method and mismatch case."""
    cases = {'nominal': (1.0, 1.0), 'mass +20 %': (1.2, 1.0),
             'resonance -10 %': (1.0, 0.9), 'both': (1.2, 0.9)}
    out = {}
    for case, (ms, fs) in cases.items():
        s = dataclasses.replace(setup, mass_scale=(ms,),
                                frequency_scale=(fs,))
        row = {}
        for name in ('bd', 'mr'):
            row[name + ' physical theta'] = error_figures(
                loop.run_method(s, name))['rms']
            th, _ = ilc.converged(s, ORDERS, name)
            row[name + ' ILC theta'] = error_figures(
                loop.run_method(s, name, theta=th))['rms']
            row[name + ' ILC theta value'] = th[0].tolist()
        row['ptc (nominal model)'] = error_figures(
            loop.run_method(s, 'ptc'))['rms']
        row['lower bound (true plant)'] = _lb(s)
        out[case] = row
    return out


def jerk_table(setup):
    """Snap-limited with mr acc + snap vs jerk-limited with acc only."""
    mv = setup.move
    jl = baselines.jerk_limited(setup.reference, (mv['v'], mv['a'], mv['j']))
    refs = {'snap-limited': None, 'jerk-limited (Ruckig)': jl}
    cases = [
        ('snap-limited', 'mr', (1, 2, 4), 'physical'),
        ('snap-limited', 'mr', (1, 2, 4), 'ILC'),
        ('snap-limited', 'mr', (1, 2), 'physical'),
        ('jerk-limited (Ruckig)', 'sampled', (1, 2), 'physical'),
        ('jerk-limited (Ruckig)', 'bd', (1, 2), 'physical'),
        ('jerk-limited (Ruckig)', 'mr', (1, 2), 'physical'),
        ('jerk-limited (Ruckig)', 'mr', (1, 2), 'ILC'),
        ('jerk-limited (Ruckig)', 'mr', (1, 2, 4), 'ILC'),
    ]
    rows = []
    for ref_name, diff, orders, theta in cases:
        ref = refs[ref_name]
        th = None
        if theta == 'ILC':
            th, _ = ilc.converged(setup, orders, diff, reference=ref)
        fig = error_figures(loop.run_method(setup, diff, theta=th,
                                            orders=orders, reference=ref))
        rows.append(dict(reference=ref_name, differentiator=diff,
                         orders=list(orders), theta=theta, **fig))
    for ref_name, ref in refs.items():
        rows.append(dict(reference=ref_name, differentiator='free u_ff',
                         orders=[], theta='lower bound',
                         rms=_lb(setup, reference=ref)))
    seq = setup.reference.sequences[0]
    return dict(rows=rows, move_time=[p.duration for p in seq.profiles],
                ruckig_peaks=np.abs(jl.evaluate(np.linspace(
                    0, jl.duration, 20001))).max(axis=(0, 1)).tolist())


def _fmt(v):
    return '%.3g' % v if isinstance(v, float) else v


def main(argv=None):
    """Print the tables (markdown); --json writes them."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'baselines')
    args = p.parse_args(argv)
    setup = experiment.paper_setup()
    res = dict(machine=machine(), demo=demo_table(setup),
               claims=claims_table(setup),
               mismatch=mismatch_table(setup), jerk=jerk_table(setup))
    print(machine(), '\n')
    d = res['demo']
    keys = ('rms', 'max', 'rms_acceleration', 'rms_constant_velocity',
            'rms_settling', 'max_settling')
    print('## Offline demo table, PTC added (RMS e(t) [rad])\n')
    print(md_table(['method'] + list(keys) + ['RMS / lower bound'], [
        [m] + [_fmt(d[m][k]) for k in keys]
        + ['%.0f' % (d[m]['rms'] / d['lower_bound']['rms'])]
        for m in methods.NAMES]))
    print('\nfree u_ff lower bound: RMS %.3g\n' % d['lower_bound']['rms'])
    print('## The paper\'s claims per phase (RMS e(t) [rad])\n')
    keys = ('rms', 'rms_acceleration', 'rms_settling', 'max_settling')
    print(md_table(['feedforward', 'theta'] + list(keys), [
        ['%s %s' % (r['differentiator'], tuple(r['orders'])), r['theta']]
        + [_fmt(r[k]) for k in keys] for r in res['claims']]))
    print()
    mm = res['mismatch']
    cols = [c for c in mm['nominal'] if not c.endswith('value')]
    print('## Model mismatch (RMS e(t) [rad]; nominal model unchanged)\n')
    print(md_table(['true plant'] + cols, [
        [case] + [_fmt(mm[case][c]) for c in cols] for case in mm]))
    jt = res['jerk']
    print('\n## Why snap? (move time %s s both)\n' % jt['move_time'])
    keys = ('rms', 'max', 'rms_acceleration', 'rms_settling',
            'max_settling')
    print(md_table(['reference', 'feedforward', 'theta'] + list(keys), [
        [r['reference'], '%s %s' % (r['differentiator'], tuple(r['orders'])),
         r['theta']] + [_fmt(r.get(k, '')) for k in keys]
        for r in jt['rows']]))
    if args.json:
        write_result(args.json, res)


if __name__ == '__main__':
    main()
