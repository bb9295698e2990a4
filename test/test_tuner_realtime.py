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
``tuner --realtime``: ILC trials on the real-time loop, as on a machine.

The real-time plant simulator (processes, ``SCHED_FIFO``) stands in for
the robot, with +20 % mass and -10 % resonance; the tuner sees only the
loop's topics, services and parameters.  A short run: the RMS falls from
trial to trial and the params file, PNG and JSON are written; the same
on the topic-based hardware command path; an abort bound below the
error aborts the first trial and leaves theta as it was.
"""

import json
import os

import pytest
import yaml

from ff_snap_ros.apps import tuner

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MISMATCH = ['--mass-scale', '1.2', '--frequency-scale', '0.9']


def tune(tmp_path, domain_id, *extra):
    out = str(tmp_path / 'out')
    code = tuner.main(['--realtime', '--differentiators', 'mr', '--out', out,
                       '--domain-id', str(domain_id)] + MISMATCH +
                      list(extra))
    with open(os.path.join(out, 'tuner_mr.json')) as f:
        return code, out, json.load(f)


def assert_outputs(out, result):
    with open(os.path.join(out, 'theta_mr.yaml')) as f:
        params = yaml.safe_load(f)['/**']['ros__parameters']
    assert params['theta'] == pytest.approx(result['theta'], rel=1e-12)
    assert params['differentiator'] == 'mr'
    assert os.path.getsize(os.path.join(out, 'mr_convergence.png')) > 1000
    for t in result['trials']:
        assert set(t) >= {'theta', 'rms_on_sample', 'rms_fine', 'missed',
                          'aborted'}


def learned(result):
    return [t for t in result['trials'] if t['kind'] == 'ilc'
            and not t['repeated']]


def test_realtime_trials_lower_the_error(tmp_path, domain_id):
    code, out, result = tune(tmp_path, domain_id, '--trials', '3')
    assert code == 0, result['status']
    assert result['method'] == 'mr' and result['status'] == 'done'
    assert result['error'] == 'fine'         # the simulator sends y(t)
    trials = learned(result)
    assert len(trials) == 3
    rms = [t['rms_fine'] for t in trials]
    assert rms[1] < 0.5 * rms[0] and rms[2] < 0.5 * rms[1], rms
    assert all(t['rms_on_sample'] > 0 for t in trials)
    # The theta left set and written is the last one a trial ran with.
    assert result['theta'] == trials[-1]['theta']
    assert_outputs(out, result)


def test_realtime_trials_on_topic_based_hardware(tmp_path, domain_id):
    code, out, result = tune(tmp_path, domain_id, '--trials', '2',
                             '--command-interface', 'topic_based',
                             '--error', 'on-sample')
    assert code == 0, result['status']
    assert result['error'] == 'on-sample'
    rms = [t['rms_on_sample'] for t in learned(result)]
    assert len(rms) == 2 and rms[1] < 0.5 * rms[0], rms
    assert_outputs(out, result)


def test_an_error_beyond_the_bound_aborts_and_restores_theta(tmp_path,
                                                             domain_id):
    code, out, result = tune(tmp_path, domain_id, '--trials', '2',
                             '--abort-error', '1e-5')
    assert code == 1
    assert result['status'] == 'aborted'
    first = result['trials'][0]
    assert first['aborted'] and '|e[' in first['reason']
    assert len(result['trials']) == 1
    assert result['theta'] == first['theta']     # as it was before
    assert_outputs(out, result)
