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
loop's topics, services and parameters.  One loop (the ``machine``
fixture) serves the tunings that attach to it, as on a robot: the RMS
falls from trial to trial and the params file, PNG and JSON are written;
an abort bound below the error aborts the first trial and leaves theta as
it was; ``--dry-run`` measures, shrinks the step to the effort limit and
sets nothing; a peak effort beyond the limit is refused before any trial;
Ctrl-C keeps the last good theta on feedforward_node.  The topic-based
hardware command path brings up its own loop.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter_client import AsyncParameterClient
import yaml

from ff_snap_ros.apps import tuner, tuner_realtime
from ff_snap_ros.core import trials as tr
from ff_snap_ros.nodes.common import make_executor
from rosutil import Probe, spin, stop_process

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MISMATCH = ['--mass-scale', '1.2', '--frequency-scale', '0.9']


class Machine:
    """The simulated machine's loop, and a client of its parameters."""

    def __init__(self, domain_id, out):
        self.domain_id, self.out = domain_id, out
        self.setup = tuner_realtime.default_setup(
            tuner._parser().parse_args(['--realtime'] + MISMATCH))
        self.loop = tuner_realtime.simulated_loop(self.setup, 'mr', out,
                                                  domain_id)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.executor = make_executor('single', self.ctx)
        self.node = Probe(self.ctx, 'machine_probe')
        self.executor.add_node(self.node)
        self.clients = {}

    def param(self, node, name):
        """Return a parameter of one of the loop's nodes, as ros2 param get."""
        client = self.clients.setdefault(node, AsyncParameterClient(
            self.node, node))
        spin(self.executor, client.services_are_ready, 30.0)
        future = client.get_parameters([name])
        spin(self.executor, future.done, 10.0)
        return rclpy.parameter.parameter_value_to_python(
            future.result().values[0])

    def theta(self):
        """Return feedforward_node's theta."""
        return list(self.param('feedforward_node', 'theta'))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.loop.stop()


@pytest.fixture(scope='module')
def machine(module_domain_id, tmp_path_factory):
    m = Machine(module_domain_id, str(tmp_path_factory.mktemp('machine')))
    try:
        m.loop.start()
        m.loop.wait_for_graph(60)
        yield m
    finally:
        m.close()


def tune(out, domain_id, *extra):
    out = str(out)
    code = tuner.main(['--realtime', '--differentiators', 'mr', '--out', out,
                       '--domain-id', str(domain_id)] + MISMATCH +
                      list(extra))
    return code, out, result_of(out)


def result_of(out):
    with open(os.path.join(out, 'tuner_mr.json')) as f:
        return json.load(f)


def attached(machine, tmp_path, *extra):
    """Tune the machine's loop from the nominal theta."""
    return tune(tmp_path / 'out', machine.domain_id, '--attach',
                '--theta0', 'nominal', *extra)


def assert_outputs(out, result):
    with open(os.path.join(out, 'theta_mr.yaml')) as f:
        params = yaml.safe_load(f)['/**']['ros__parameters']
    assert params['theta'] == pytest.approx(result['theta'], rel=1e-12)
    assert params['differentiator'] == 'mr'
    assert os.path.getsize(os.path.join(out, 'mr_convergence.png')) > 1000
    for t in result['trials']:
        assert set(t) >= {'theta', 'rms_on_sample', 'rms_fine', 'missed',
                          'aborted', 'repeated', 'attempt',
                          'predicted_peak_effort'}


def learned(result):
    return [t for t in result['trials'] if t['kind'] == 'ilc'
            and not t['repeated']]


# First, before the machine of the module is up: its own loop.
def test_realtime_trials_on_topic_based_hardware(tmp_path, domain_id):
    code, out, result = tune(tmp_path / 'out', domain_id, '--trials', '2',
                             '--command-interface', 'topic_based',
                             '--error', 'on-sample')
    assert code == 0, result['status']
    assert result['error'] == 'on-sample'
    rms = [t['rms_on_sample'] for t in learned(result)]
    assert len(rms) == 2 and rms[1] < 0.5 * rms[0], rms
    assert_outputs(out, result)


def test_realtime_trials_lower_the_error(machine, tmp_path):
    code, out, result = attached(machine, tmp_path, '--trials', '3')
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
    assert machine.theta() == pytest.approx(result['theta'], rel=1e-15)
    # feedback_node's max_effort, read over its parameters, and the
    # predicted peak effort of every trial within it.
    assert result['max_effort'] == 1e3
    assert all(0 < t['predicted_peak_effort'] < 0.8e3 for t in trials)
    assert_outputs(out, result)


def test_an_error_beyond_the_bound_aborts_and_restores_theta(machine,
                                                             tmp_path):
    code, out, result = attached(machine, tmp_path, '--trials', '2',
                                 '--abort-error', '1e-5')
    assert code == 1
    assert result['status'] == 'aborted'
    first = result['trials'][0]
    assert first['aborted'] and '|e[' in first['reason']
    assert len(result['trials']) == 1
    assert result['theta'] == first['theta']     # as it was before
    assert machine.theta() == pytest.approx(first['theta'], rel=1e-15)
    assert_outputs(out, result)


def test_dry_run_shrinks_to_the_effort_limit_and_sets_nothing(
        machine, tmp_path, capsys):
    """
    --dry-run: one measuring trial, the next theta printed, not set.

    The effort limit lies between the peak effort of the nominal theta
    and that of the ILC's next step, so the step is shrunk to it.
    """
    plan = tr.plan_trial(machine.setup)
    theta0 = machine.setup.theta().reshape(-1)
    peak0 = np.abs(tr.predicted_effort(plan, 'mr', theta0, (1, 2, 4))).max()
    limit = 1.05 * peak0
    code, out, result = attached(
        machine, tmp_path, '--dry-run', '--trials', '3',
        '--effort-margin', repr(float(limit / 1e3)))
    text = capsys.readouterr().out
    assert code == 0, result['status']
    assert result['status'] == 'dry-run'
    # One trial learned from (a loaded machine may make it repeat first).
    assert len(learned(result)) == 1
    assert all(t['theta'] == pytest.approx(list(theta0), rel=1e-15)
               for t in result['trials'])
    assert result['theta'] == pytest.approx(list(theta0), rel=1e-15)
    assert machine.theta() == pytest.approx(list(theta0), rel=1e-15)
    nxt = np.array(result['theta_next'])
    assert np.abs(nxt - theta0).max() > 0
    assert 'dry run: next theta' in text and 'step shrunk' in text, text
    peak = np.abs(tr.predicted_effort(plan, 'mr', nxt, (1, 2, 4))).max()
    assert peak == pytest.approx(limit, rel=1e-6)
    assert_outputs(out, result)


def test_a_peak_effort_beyond_the_limit_is_refused(machine, tmp_path,
                                                   capsys):
    code, out, result = attached(machine, tmp_path, '--trials', '2',
                                 '--effort-margin', '1e-9')
    text = capsys.readouterr().out
    assert code == 1
    assert result['status'].startswith('refused: ')
    assert "feedback_node's max_effort (1e+03)" in result['status']
    assert 'REFUSED' in text
    assert result['trials'] == []
    assert result['max_effort'] == 1e3
    assert machine.theta() == pytest.approx(result['theta'], rel=1e-15)


def learned_lines(text):
    return [line for line in text.splitlines() if line.startswith('trial ')
            and 'repeat' not in line and 'ABORTED' not in line]


def test_ctrl_c_keeps_the_last_good_theta_and_writes(machine, tmp_path):
    out = tmp_path / 'out'
    log = tmp_path / 'tuner.log'
    # The tuner of this source tree, its lines as they come.
    src = os.path.dirname(os.path.dirname(tuner_realtime.__file__))
    env = dict(os.environ, PYTHONUNBUFFERED='1', PYTHONPATH=os.pathsep.join(
        [os.path.dirname(src)] + os.environ.get('PYTHONPATH', '').split(
            os.pathsep)))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'ff_snap_ros.apps.tuner', '--realtime',
         '--attach', '--theta0', 'nominal', '--differentiators', 'mr',
         '--trials', '20', '--out', str(out), '--domain-id',
         str(machine.domain_id)] + MISMATCH,
        env=env, stdout=open(log, 'w'), stderr=subprocess.STDOUT)
    end = time.monotonic() + 120
    while len(learned_lines(log.read_text())) < 2:
        assert proc.poll() is None and time.monotonic() < end, \
            log.read_text()
        time.sleep(0.1)
    time.sleep(1.0)                         # into the next trial
    assert stop_process(proc, 60.0, signal.SIGINT) == 1, log.read_text()
    result = result_of(str(out))
    assert result['status'] == 'interrupted', log.read_text()
    good = [t for t in learned(result) if not t['aborted']]
    assert len(good) >= 2
    assert result['theta'] == good[-1]['theta']
    assert machine.theta() == pytest.approx(good[-1]['theta'], rel=1e-15)
    assert 'interrupted' in log.read_text()
    assert 'Traceback' not in log.read_text()
    assert_outputs(str(out), result)
