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
The first hour (README, docs/first_hour.md): five bare ``ros2 run``.

The five installed executables, each with no parameter at all (the ROS
domain alone, from the fixture), the trajectory last as the README says:
they make one real-time loop that tracks the paper's move at the mr
level, report no mismatch, and stop on SIGINT with the run written.
"""

import json
import os
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticArray
from ff_snap_ros import bringup
import pytest
from rosutil import Probe, spin, stop_process
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def readme_commands():
    """Return the ``ros2 run ff_snap_ros`` commands of the README's hour."""
    from test_readme import _commands
    text = open(os.path.join(REPO, 'README.md')).read()
    start = text.index('## The first hour')
    return _commands(text[start:text.index('\n## ', start)])


def test_five_bare_ros2_run_commands_track_the_move(ros, executor, sub_env,
                                                    tmp_path):
    probe = Probe(ros[0])
    executor.add_node(probe)
    rms = probe.listen(JointState, 'tracking_error_rms')
    reports = probe.listen(DiagnosticArray, '/diagnostics', 10)

    def up(name):
        return any(s.hardware_id == '/' + name for m in reports
                   for s in m.status)
    procs, logs = {}, {}
    cmds = readme_commands()
    # As written: five bare commands, the trajectory last.
    assert cmds == [['plant_simulator_node'], ['feedback_node'],
                    ['feedforward_node'], ['logger_node'],
                    ['trajectory_node']]
    first = [c[0] for c in cmds[:-1]]

    def start(name):
        logs[name] = tmp_path / (name + '.log')
        procs[name] = subprocess.Popen(
            [bringup.executable(name)], env=sub_env, cwd=tmp_path,
            stdout=open(logs[name], 'w'), stderr=subprocess.STDOUT)
    try:
        for name in first:
            start(name)
        spin(executor, lambda: all(up(n) for n in first), 120)
        start('trajectory_node')
        spin(executor, lambda: up('trajectory_node'), 120)
        # The move lasts 0.94 s from the reference's start: 2 s of e(t).
        spin(executor, lambda: len(rms) > 1 and stamp(rms[-1]) - stamp(
            rms[0]) >= 2.0, 120)
    finally:
        codes = {name: stop_process(p) for name, p in procs.items()}
    text = {name: log.read_text() for name, log in logs.items()}
    assert codes == dict.fromkeys(procs, 0), text
    for name, t in text.items():
        assert 'mismatch' not in t and 'Traceback' not in t, (name, t)
    assert not [kv.key for m in reports for s in m.status for kv in s.values
                if kv.key.startswith('mismatch')]
    # The loop tracks at the mr level all along, in the live topic and in
    # the run's summary: RMS of e(t) below 1e-4 rad, in the acceleration
    # phases too (mr 6.7e-6 in lockstep, bd 5.7e-4, feedback alone 4.8e-3);
    # the max far below feedback alone's 1.1e-2.
    worst = max(rms, key=lambda m: max(m.position))
    assert max(worst.position) < 1e-4, (
        'RMS %g at %.3f s of %.3f s; the nodes said %s'
        % (max(worst.position), stamp(worst) - stamp(rms[0]),
           stamp(rms[-1]) - stamp(rms[0]), last_reports(reports)))
    assert max(rms[-1].effort) < 1e-3
    with open(os.path.join(tmp_path, 'ff_snap_ros_runs', 'run.json')) as f:
        run = json.load(f)
    assert run['all']['rms'] < 1e-4 and run['all']['max'] < 1e-3, run
    assert run['joints'][0]['rms_acceleration'] < 1e-4, run   # the move
    assert run['samples'] >= 400 and run['gaps'] == 0, run


def last_reports(reports):
    """Return each node's last /diagnostics values but the lateness."""
    out = {}
    for m in reports:
        for st in m.status:
            out[st.hardware_id] = {kv.key: kv.value for kv in st.values
                                   if 'lateness' not in kv.key}
    return out


def stamp(msg):
    """Return a message's stamp [s]."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_the_plant_runs_in_real_time_and_says_so(sub_env, tmp_path):
    """What the first terminal shows: real time, D, margins, SCHED_FIFO."""
    proc = subprocess.Popen([bringup.executable('plant_simulator_node')],
                            env=sub_env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    end = time.monotonic() + 60
    seen = []
    while time.monotonic() < end and not any('plant: ' in s for s in seen):
        seen.append(proc.stdout.readline())
    assert stop_process(proc) == 0
    text = ''.join(seen) + proc.stdout.read()
    assert 'plant: 1 joints, realtime' in text, text
    assert 'actuation delay 0.005 s' in text, text
    assert 'SCHED_FIFO 80' in text or 'refused' in text, text
