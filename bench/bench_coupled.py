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
Coupled axes and rational bases: the paper's future work, offline.

1. The coupled stage (``core.coupled.CoupledStage``: each axis 1/(m s^2),
   the paper's mode driven by both motors and seen by both encoders
   through c = [1, 0.7]), the paper's K on each axis, 5 ms / 250 us: one
   axis moves the paper's move while the other holds, and both move it
   (diagonal).  Theta as a matrix (``core.mimo``): diagonal or full,
   least squares on the fine grid (the fixed point of norm-optimal ILC),
   the physical values, norm-optimal ILC trials with the data-driven
   gradient, MIMO PTC, and the free per-sample lower bound.
2. Transfer: Theta learned on two moves (the paper's move of axis 1,
   axis 2 holding, and the same of axis 2), run on unseen moves, against
   each move's own optimum.  (One move whose axes' references are
   proportional, as the diagonal one, leaves the full Theta undetermined:
   it cannot tell which axis's reference a column belongs to.)
3. Rational bases on the paper's plant and on the 2-resonance plant
   (54 and 140 Hz): the continuous form (the fast zero in the
   denominator) and the sampled-data form (the ZOH sampling zeros in the
   denominator), physical and learned; where the error of each lies
   (on the samples or between them; per position in mr's 4-sample frame).
4. The sampled-data rational bases under model mismatch (+20 % mass,
   -10 % frequency): nominal, re-learned theta, re-learned denominator.

``--json [PATH]`` writes every number with the machine, date, commit and
command (bench/results/coupled.json).
"""

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, md_table, write_result  # noqa: E402
from ff_snap_ros.core import coupled, experiment, loop, mimo  # noqa: E402
from ff_snap_ros.core import rational  # noqa: E402
from ff_snap_ros.core.plant import ModalModel  # noqa: E402

HZ = 2 * math.pi
STAGE = coupled.CoupledStage()
LAYOUT = ('viscous', 'mass', 'snap')
MOVES = {'one axis moves, the other holds': (1.0, 0.0),
         'diagonal: both move': (1.0, 1.0)}
LEARN = ((1.0, 0.0), (0.0, 1.0))
UNSEEN = {'diagonal': dict(scale=(1.0, 1.0)),
          'anti-diagonal': dict(scale=(1.0, -1.0)),
          'axis 2 at 0.3 of axis 1': dict(scale=(1.0, 0.3)),
          'half the distance, axis 1': dict(scale=(0.5, 0.0)),
          'other moves: 0.03 then -0.02 rad': dict(
              scale=(1.0, 1.0), move=dict(moves=(0.03, -0.02)))}
SAMPLED_ORDERS = (2, 3, 4, 5)
PLANTS = {'paper (54 Hz)': ModalModel(),
          '2 modes: 54, 140 Hz': ModalModel(
              k=(-1.0, 1.0), zeta=(0.01,) * 2, omega=(HZ * 54, HZ * 140))}


def _rms(e):
    rms = np.sqrt(np.mean(np.asarray(e) ** 2, axis=-1))
    return [float(v) for v in np.atleast_1d(rms)]


def _ls(lifted, psi, n_basis, structure='full'):
    mask = mimo.structure_mask(lifted.setup.n_joints, n_basis, structure)
    theta = lifted.least_squares(psi, mask)
    return _rms(lifted.error(theta @ psi)), theta


def stage_zeros():
    """ZOH zeros of the stage that a stable inverse takes (not -1)."""
    z = STAGE.sampled_zeros(experiment.paper.TS)
    return z[np.abs(np.abs(z) - 1.0) > 1e-6]


def coupled_rows(lifted):
    """Every feedforward on one move of the coupled stage: RMS per axis."""
    setup = lifted.setup
    rows = {'feedback only': _rms(lifted.e0)}
    mr = mimo.reference_bases(setup, (1, 2, 4), 'mr')
    bd = mimo.reference_bases(setup, (1, 2, 4), 'bd')
    phys = mimo.physical_theta(STAGE, LAYOUT)
    diag = phys * mimo.structure_mask(2, 3, 'diagonal')
    rows['diagonal mr theta, physical (the paper\'s, per axis)'] = _rms(
        lifted.error(diag @ mr))
    rows['diagonal mr theta (least squares)'] = _ls(lifted, mr, 3,
                                                    'diagonal')[0]
    rows['full mr theta (least squares)'] = _ls(lifted, mr, 3)[0]
    rows['full bd theta (least squares)'] = _ls(lifted, bd, 3)[0]
    rows['low-frequency extension m s^2 I + D c c\' s^4, mr'] = _rms(
        lifted.error(phys @ mr))
    q = STAGE.zero_polynomial()
    modal = mimo.modal_bases(setup, q[1], q[2])
    rows['rational xi_mr^2 (r\'\'/q~), physical theta and q~'] = _rms(
        lifted.error(phys @ modal))
    rows['rational xi_mr^2 (r\'\'/q~), model q~, full theta (LS)'] = _ls(
        lifted, modal, 3)[0]
    x, theta = mimo.fit_denominator(
        lifted, mimo.continuous_denominator(setup, 1 / STAGE.omega[0]),
        [0.05, 0.5], 3, iterations=150)
    rows['rational xi_mr^2 (r\'\'/q~), learned q~ and theta'] = _rms(
        lifted.error(theta @ mimo.continuous_denominator(
            setup, 1 / STAGE.omega[0])(x)))
    _, errors = mimo.ilc_trials(setup, modal, mimo.structure_mask(2, 3,
                                                                  'full'),
                                mimo.trial_gradient(setup), trials=6,
                                w_delta=1e-2, w_theta=1e-9)
    rows['the same, norm-optimal ILC, trial 6 (data-driven G)'] = _rms(
        errors[-1])
    rows['MIMO PTC (multirate inversion, 4-sample frames)'] = _rms(
        lifted.error(mimo.ptc_inputs(setup)))
    sampled = mimo.sampled_rational_psi(setup, SAMPLED_ORDERS, stage_zeros())
    rows['sampled-data rational, G_d\'s zeros, full theta (LS)'] = _ls(
        lifted, sampled, len(SAMPLED_ORDERS))[0]
    rows['free per-sample u_ff lower bound'] = _rms(lifted.lower_bound()[1])
    return rows, dict(learned_q=[float(x[0]) / STAGE.omega[0],
                                 float(x[1]) / STAGE.omega[0] ** 2],
                      model_q=q[1:].tolist(),
                      ilc_trials=[_rms(e) for e in errors])


def transfer_rows():
    """Theta learned on one move of each axis, run on unseen moves."""
    q = STAGE.zero_polynomial()
    kinds = {
        'full mr theta': lambda s: mimo.reference_bases(s, (1, 2, 4), 'mr'),
        'rational xi_mr^2 (r\'\'/q~)': lambda s: mimo.modal_bases(
            s, q[1], q[2]),
        'sampled-data rational': lambda s: mimo.sampled_rational_psi(
            s, SAMPLED_ORDERS, stage_zeros())}
    nb = {'full mr theta': 3, 'rational xi_mr^2 (r\'\'/q~)': 3,
          'sampled-data rational': len(SAMPLED_ORDERS)}
    learn = [mimo.LiftedLoop(mimo.coupled_setup(STAGE, scale=sc))
             for sc in LEARN]
    thetas = {k: mimo.least_squares([(lf, f(lf.setup)) for lf in learn],
                                    mimo.structure_mask(2, nb[k], 'full'))
              for k, f in kinds.items()}
    out = {}
    for name, kw in UNSEEN.items():
        lifted = mimo.LiftedLoop(mimo.coupled_setup(STAGE, **kw))
        row = {}
        for k, f in kinds.items():
            psi = f(lifted.setup)
            used = _rms(lifted.error(thetas[k] @ psi))
            own = _ls(lifted, psi, nb[k])[0]
            row[k] = dict(rms=used, own=own,
                          ratio=max(u / o for u, o in zip(used, own)))
        out[name] = row
    return out


def _split(setup, e):
    """RMS of e(t) on the samples, between them, and per mr frame slot."""
    n = setup.substeps
    e = np.asarray(e)[0]
    on = e[::n]
    slots = [float(np.sqrt(np.mean(on[i::4] ** 2))) for i in range(4)]
    return dict(all=_rms(e), on_sample=_rms(on),
                intersample=_rms(e.reshape(-1, n)[:, 1:].reshape(-1)),
                slots=slots)


def _pairs(z):
    """Complex numbers as [re, im] pairs, for the JSON file."""
    return [[float(np.real(v)), float(np.imag(v))] for v in z]


def plant_rows(model):
    """Rational bases on one single-axis plant, with the decomposition."""
    setup = experiment.paper_setup(plant=model)
    lifted = mimo.LiftedLoop(setup)
    ts, rows, splits = setup.ts, {}, {}

    def put(name, e):
        rows[name] = _rms(e)[0]
        splits[name] = _split(setup, e)
    for orders in ((1, 2, 4), (1, 2, 3, 4)):
        psi = mimo.reference_bases(setup, orders, 'mr')
        put('mr %s, least squares' % (orders,),
            lifted.error(_ls(lifted, psi, len(orders))[1] @ psi))
    if model.modes == 1:
        tau = 2 * model.zeta[0] / model.omega[0]
        psi = mimo.modal_bases(setup, tau, 0.0)
        theta = mimo.physical_theta(coupled.CoupledStage(shape=((1.0,),)),
                                    LAYOUT)
        put('continuous rational xi_mr^2 (r\'\'/(1 + tau s)), physical',
            lifted.error(theta @ psi))
        put('continuous rational, least squares',
            lifted.error(_ls(lifted, psi, 3)[1] @ psi))
        put('PTC (nominal model)', loop.run_method(setup, 'ptc').e_fine)
    orders = (2, 3, 4) if model.modes == 1 else (2, 3, 4, 5, 6)
    theta, zeros = rational.sampled_theta(model, ts, orders)
    psi = mimo.sampled_rational_psi(setup, orders, zeros)
    put('sampled-data rational, model N_d, physical theta',
        lifted.error(theta[None] @ psi))
    put('sampled-data rational, model N_d, least squares',
        lifted.error(_ls(lifted, psi, len(orders))[1] @ psi))
    start = np.poly(np.asarray(zeros) * 0.9).real[1:]
    coef, th = mimo.fit_denominator(
        lifted, mimo.sampled_denominator(setup, orders), start, len(orders),
        iterations=300)
    put('sampled-data rational, learned N~ (from 0.9 x the zeros)',
        lifted.error(th @ mimo.sampled_rational_psi(
            setup, orders, mimo.roots_of(coef))))
    u_on, *_ = np.linalg.lstsq(lifted.t[::setup.substeps],
                               lifted.e0[0, ::setup.substeps], rcond=None)
    put('free u_ff, on-sample error only', lifted.error(u_on[None]))
    put('free u_ff lower bound (fine grid)', lifted.lower_bound()[1])
    return dict(rms=rows, split=splits, physical_theta=theta.tolist(),
                model_zeros=_pairs(zeros),
                learned_zeros=_pairs(mimo.roots_of(coef)))


MISMATCH = {'+20 % mass': (1.2, 1.0), '-10 % frequency': (1.0, 0.9),
            'both': (1.2, 0.9)}


def mismatch_rows():
    """Run the paper's plant mismatched, the nominal model unchanged."""
    out = {}
    orders = (2, 3, 4)
    for name, (ms, fs) in MISMATCH.items():
        setup = experiment.paper_setup(mass_scale=(ms,), frequency_scale=(fs,))
        lifted = mimo.LiftedLoop(setup)
        mr = mimo.reference_bases(setup, (1, 2, 4), 'mr')
        theta, zeros = rational.sampled_theta(setup.nominal, setup.ts, orders)
        psi = mimo.sampled_rational_psi(setup, orders, zeros)
        coef, learned = mimo.fit_denominator(
            lifted, mimo.sampled_denominator(setup, orders),
            np.poly(zeros).real[1:], len(orders), iterations=300)
        row = {
            'mr (1, 2, 4), nominal physical theta': lifted.error(
                setup.theta((1, 2, 4)) @ mr),
            'mr (1, 2, 4), least squares on the plant': lifted.error(
                _ls(lifted, mr, 3)[1] @ mr),
            'sampled-data rational, nominal N_d and theta': lifted.error(
                theta[None] @ psi),
            'sampled-data rational, nominal N_d, least squares':
                lifted.error(_ls(lifted, psi, 3)[1] @ psi),
            'sampled-data rational, N~ and theta learned': lifted.error(
                learned @ mimo.sampled_rational_psi(
                    setup, orders, mimo.roots_of(coef))),
            'free u_ff lower bound': lifted.lower_bound()[1]}
        out[name] = {k: _rms(v)[0] for k, v in row.items()}
    return out


def _fmt(v):
    return ' / '.join('%.3g' % x for x in v)


def main(argv=None):
    """Print the tables (markdown); --json writes them."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'coupled')
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    res = dict(machine=machine(), coupled={}, notes={})
    for name, scale in MOVES.items():
        lifted = mimo.LiftedLoop(mimo.coupled_setup(STAGE, scale=scale))
        res['coupled'][name], res['notes'][name] = coupled_rows(lifted)
    res['transfer'] = transfer_rows()
    res['plants'] = {n: plant_rows(m) for n, m in PLANTS.items()}
    res['mismatch'] = mismatch_rows()
    res['seconds'] = time.perf_counter() - t0
    print(machine(), '\n')
    print('1. Coupled stage, RMS e(t) [rad], axis 1 / axis 2 '
          '(zeros of G: %s rad/s)\n' % np.array2string(
              STAGE.transmission_zeros(), precision=1))
    names = list(MOVES)
    rows = [[r] + [_fmt(res['coupled'][n][r]) for n in names]
            for r in res['coupled'][names[0]]]
    print(md_table(['feedforward'] + names, rows))
    print('\n2. Transfer: theta learned on a move of each axis alone; RMS '
          'axis 1 / axis 2 (worst ratio to the move\'s own optimum)\n')
    kinds = list(next(iter(res['transfer'].values())))
    rows = [[m] + ['%s (%.2fx)' % (_fmt(res['transfer'][m][k]['rms']),
                                   res['transfer'][m][k]['ratio'])
                   for k in kinds] for m in res['transfer']]
    print(md_table(['unseen move'] + kinds, rows))
    for n, r in res['plants'].items():
        bound = r['rms']['free u_ff lower bound (fine grid)']
        print('\n3. %s: RMS e(t) [rad], ratio to the bound, on the samples '
              '/ between them, on-sample RMS per mr frame slot 0-3\n' % n)
        rows = [[k, '%.3g' % v, '%.1fx' % (v / bound),
                 '%.3g / %.3g' % (r['split'][k]['on_sample'][0],
                                  r['split'][k]['intersample'][0]),
                 ' '.join('%.2g' % s for s in r['split'][k]['slots'])]
                for k, v in r['rms'].items()]
        print(md_table(['feedforward', 'RMS', 'x bound', 'on / between',
                        'slots'], rows))
    print('\n4. The paper\'s plant mismatched (nominal model unchanged): '
          'RMS e(t) [rad]\n')
    cases = list(res['mismatch'])
    rows = [[k] + ['%.3g' % res['mismatch'][c][k] for c in cases]
            for k in res['mismatch'][cases[0]]]
    print(md_table(['feedforward'] + cases, rows))
    print('\n(%.0f s)' % res['seconds'])
    if args.json:
        write_result(args.json, res)


if __name__ == '__main__':
    main()
