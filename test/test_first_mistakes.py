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
The first mistakes with ``ros2 run``, each as a subprocess: code and words.

A params file with a name the node does not have, or for another node,
stops the node at once (exit 2, the reason, no traceback) instead of
leaving it on its defaults in silence; joints of another length than the
plant's are a mismatch, said once; a node on sim time with no /clock says
so, once, and how to fix it.
"""

import os
import subprocess
import time

from ff_snap_ros import bringup
from ff_snap_ros.nodes import command_line
import pytest
from rosutil import stop_process

pytestmark = pytest.mark.ros

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def refused(args, sub_env, tmp_path):
    """Run a node's command line: exit 2 with a reason; return the text."""
    proc = subprocess.run([bringup.executable(args[0])] + args[1:],
                          env=sub_env, capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    text = proc.stderr + proc.stdout
    assert proc.returncode == 2, text
    assert 'invalid parameters' in text and 'Traceback' not in text
    return text


def started(args, sub_env, tmp_path):
    """Start a node; its output goes to a log file; return (proc, log)."""
    log = tmp_path / (args[0] + '.log')
    proc = subprocess.Popen([bringup.executable(args[0])] + args[1:],
                            env=sub_env, stdout=open(log, 'w'),
                            stderr=subprocess.STDOUT, cwd=tmp_path)
    return proc, log


def wait_for(log, text, proc, timeout=90.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in log.read_text():
            return log.read_text()
        assert proc.poll() is None, log.read_text()
        time.sleep(0.2)
    raise AssertionError('%r not in:\n%s' % (text, log.read_text()))


def test_an_unknown_name_in_a_params_file_stops_the_node(sub_env, tmp_path):
    path = tmp_path / 'fb.yaml'
    given = ['feedback_node', '--ros-args', '--params-file', str(path)]
    path.write_text('feedback_node:\n  ros__parameters:\n    tss: 0.004\n'
                    '    joints: [joint1]\n')
    err = refused(given, sub_env, tmp_path)
    assert 'unknown parameter in params file %s (section /feedback_node)' \
        % path in err
    assert "'tss' (did you mean ts?)" in err and 'docs/parameters.md' in err
    # In a /** section as well (every node reads it), and with -p; the
    # message says which node has the name.
    path.write_text('/**:\n  ros__parameters:\n    sync: timer\n')
    err = refused(given, sub_env, tmp_path)
    assert 'section /**, which every node reads' in err
    assert "'sync' (a parameter of trajectory_node)" in err
    err = refused(['plant_simulator_node', '--ros-args', '-p',
                   'mdoe:=lockstep'], sub_env, tmp_path)
    assert 'unknown parameter given with -p' in err
    assert "'mdoe' (did you mean mode?)" in err


def test_a_params_file_for_another_node_stops_the_node(sub_env, tmp_path):
    path = tmp_path / 'traj.yaml'
    path.write_text('trajectory_node:\n  ros__parameters:\n'
                    '    sync: measurement\n')
    err = refused(['feedback_node', '--ros-args', '--params-file',
                   str(path)], sub_env, tmp_path)
    assert 'params file %s has no section for this node, /feedback_node ' \
        '(its sections: /trajectory_node)' % path in err
    assert 'config/paper/feedback_node.yaml' in err
    # The package's own per-node files (/**) hold another node's
    # parameters: refused as well, saying whose they are.
    other = os.path.join(REPO, 'config', 'paper', 'trajectory_node.yaml')
    err = refused(['feedback_node', '--ros-args', '--params-file', other],
                  sub_env, tmp_path)
    assert 'parameters of trajectory_node' in err
    assert 'a file for trajectory_node' in err
    # The whole loop's file is fine for each node (its own section).
    paper = os.path.join(REPO, 'config', 'paper_lockstep.yaml')
    proc, log = started(['feedback_node', '--ros-args', '--params-file',
                         paper], sub_env, tmp_path)
    wait_for(log, 'K: ControllerDesign', proc)
    assert stop_process(proc) == 0, log.read_text()


def test_rcl_section_names_and_command_lines():
    match = command_line.section_matches
    assert match('/**', '/a/feedback_node') and match('feedback_node',
                                                      '/feedback_node')
    assert match('/**/feedback_node', '/robot1/feedback_node')
    assert match('/*/feedback_node', '/robot1/feedback_node')
    assert not match('/*/feedback_node', '/feedback_node')
    assert not match('trajectory_node', '/feedback_node')
    assert command_line.params_files(
        ['x', '--ros-args', '-r', 'a:=b', '--params-file', 'f.yaml', '-p',
         'ts:=0.1', '--', '-p', 'no:=1']) == (['f.yaml'], ['ts'])


def test_joints_of_another_length_are_a_mismatch(sub_env, tmp_path):
    plant, plant_log = started(['plant_simulator_node', '--ros-args', '-p',
                                'joints:=[joint1, joint2]'], sub_env,
                               tmp_path)
    fb, fb_log = started(['feedback_node'], sub_env, tmp_path)
    try:
        text = wait_for(fb_log, 'mismatch (joints)', fb)
        time.sleep(3.0)                     # many measurements more
        text = fb_log.read_text()
        assert text.count('mismatch (joints)') == 1, text
        line = next(li for li in text.splitlines() if 'mismatch' in li)
        assert line.startswith('[ERROR]')
        assert 'has joints [joint1, joint2], this node [joint1]' in line
        assert 'set joints:=[joint1, joint2] here, or joints:=[joint1] ' \
            'there' in line
        assert '/plant_simulator_node' in line
    finally:
        codes = stop_process(fb), stop_process(plant)
    assert codes == (0, 0), (fb_log.read_text(), plant_log.read_text())
    # The summary counts what was refused.
    assert "mismatch {'joints': " in fb_log.read_text()


def test_sim_time_without_a_clock_says_so_once(sub_env, tmp_path):
    proc, log = started(['trajectory_node', '--ros-args', '-p',
                         'use_sim_time:=true'], sub_env, tmp_path)
    try:
        wait_for(log, 'no /clock has come', proc)
        time.sleep(6.0)                     # said once, not again
        text = log.read_text()
        assert text.count('no /clock has come') == 1, text
        line = next(li for li in text.splitlines() if '/clock' in li)
        assert line.startswith('[WARN]')
        assert 'use_sim_time is true' in line
        assert 'mode:=lockstep' in line and 'use_sim_time:=false' in line
    finally:
        assert stop_process(proc) == 0, log.read_text()
