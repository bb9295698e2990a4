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
``tuner --realtime`` against the lockstep ILC's converged error.

The real-time plant simulator (processes, SCHED_FIFO, D = one period,
compensated) with +20 % mass and -10 % resonance stands in for the
machine; the tuner learns from the on-sample e[k] of joint_states and
reference (what a robot gives).  Each trial's true e(t) (the simulator's
output_fine through the logger) is compared with where the lockstep ILC
converges on the same trial (offline twin, same mismatch, same gradient,
same error, 20 iterations): the first trial within 1.2x of it (1.5x with
1 urad of measurement noise) must come within 6 trials.  ``--json
[PATH]`` records every trial (bench/results/tuner-realtime.json), and for
each configuration the 1-minute load average before and after it and the
trials it repeated: the machine may be shared, and under load a loop
misses samples, which the tuner repeats.
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, md_table, report  # noqa: E402
from ff_snap_ros.apps import tuner  # noqa: E402
from ff_snap_ros.core import experiment, ilc, trials  # noqa: E402
from ff_snap_ros.core.plant import PlantOptions  # noqa: E402

#: (differentiator, gradient, noise std [rad], target ratio)
CONFIGS = (('mr', 'model', 0.0, 1.2), ('bd', 'model', 0.0, 1.2),
           ('mr', 'model', 1e-6, 1.5), ('bd', 'model', 1e-6, 1.5),
           ('mr', 'data', 0.0, 1.2))
MISMATCH = dict(mass_scale=(1.2,), frequency_scale=(0.9,))
TRIALS = 6


def lockstep_converged(diff, gradient, noise, iterations=20):
    """RMS e(t) where the lockstep ILC converges on the trial's twin."""
    setup = experiment.paper_setup(
        actuation_delay=experiment.realtime_delay(),
        options=PlantOptions(noise_std=noise, seed=0), **MISMATCH)
    plan = trials.plan_trial(setup)
    s, ref, orders = plan.setup, plan.reference, (1, 2, 4)
    if gradient == 'model':
        g = ilc.model_gradient(s, orders, diff, True, reference=ref)
    else:
        g = ilc.converged(s, orders, diff, True, reference=ref)[1]
    learner = ilc.Learner(g)
    thetas, _ = tuner.offline_trials(s, learner, s.theta(orders).reshape(-1),
                                     iterations, diff, orders, True,
                                     reference=ref)
    fine = []
    for th in thetas[-2:]:
        res = ilc.trial_error(tuner.loop.run_method(
            s, diff, theta=th.reshape(1, -1), orders=orders, reference=ref))
        fine.append(float(np.sqrt(np.mean(res ** 2))))
    return fine[-1], thetas[-1]


def realtime(diff, gradient, noise, domain_id, out):
    """Run ``tuner --realtime``; return its JSON record."""
    args = ['--realtime', '--differentiators', diff, '--gradient', gradient,
            '--trials', str(TRIALS), '--error', 'on-sample',
            '--mass-scale', '1.2', '--frequency-scale', '0.9',
            '--noise-std', repr(noise), '--out', out,
            '--domain-id', str(domain_id)]
    code = tuner.main(args)
    with open(os.path.join(out, 'tuner_%s.json' % diff)) as f:
        rec = json.load(f)
    rec['exit_code'] = code
    return rec


def evaluate(rec, converged, ratio):
    """First ILC trial (1-based) within ``ratio`` of ``converged``."""
    ilc_trials = [t for t in rec['trials'] if t['kind'] == 'ilc'
                  and not t['repeated'] and not t['aborted']]
    within = [i + 1 for i, t in enumerate(ilc_trials)
              if t['rms_fine'] is not None
              and t['rms_fine'] <= ratio * converged]
    return dict(rms_fine=[t['rms_fine'] for t in ilc_trials],
                rms_on_sample=[t['rms_on_sample'] for t in ilc_trials],
                first_within=within[0] if within else None,
                injection_trials=sum(t['kind'] == 'injection'
                                     for t in rec['trials']),
                repeated=sum(t['repeated'] for t in rec['trials']),
                passed=bool(within) and within[0] <= TRIALS)


def main(argv=None):
    """Run every configuration and report."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'tuner-realtime')
    p.add_argument('--domain-id', type=int, default=225)
    p.add_argument('--only', nargs='*', type=int, default=None,
                   help='indices of CONFIGS to run')
    args = p.parse_args(argv)
    rows = []
    work = tempfile.mkdtemp(prefix='bench_tuner_rt_')
    for i, (diff, gradient, noise, ratio) in enumerate(CONFIGS):
        if args.only is not None and i not in args.only:
            continue
        conv, theta = lockstep_converged(diff, gradient, noise)
        load = os.getloadavg()[0]
        rec = realtime(diff, gradient, noise, args.domain_id,
                       os.path.join(work, str(i)))
        row = dict(method=diff, gradient=gradient, noise_std=noise,
                   ratio=ratio, lockstep_converged_rms_fine=conv,
                   lockstep_theta=theta.tolist(), status=rec['status'],
                   theta=rec['theta'],
                   load_average=[round(load, 2),
                                 round(os.getloadavg()[0], 2)],
                   lost=sum(t.get('lost', 0) for t in rec['trials']),
                   **evaluate(rec, conv, ratio))
        rows.append(row)
    report(args.json, dict(configs=rows, trials_budget=TRIALS,
                           mismatch=MISMATCH), _text)
    return 0 if all(r['passed'] for r in rows) else 1


def _text(payload):
    head = ['method', 'gradient', 'noise', 'lockstep RMS e(t)',
            'RMS e(t) per trial', 'first within', 'target', 'repeated',
            'status', 'load', 'pass']
    print(md_table(head, [
        [r['method'], r['gradient'], '%g' % r['noise_std'],
         '%.3e' % r['lockstep_converged_rms_fine'],
         ' '.join('-' if v is None else '%.2e' % v
                  for v in r['rms_fine']),
         r['first_within'], '%.1fx in %d' % (r['ratio'],
                                             payload['trials_budget']),
         r['repeated'], r['status'],
         '%.1f-%.1f' % tuple(r['load_average']),
         'yes' if r['passed'] else 'NO'] for r in payload['configs']]))


if __name__ == '__main__':
    raise SystemExit(main())
