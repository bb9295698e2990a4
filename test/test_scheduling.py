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
The operating system's side of real time (ff_snap_ros.nodes.scheduling).

Each request runs in a child process, so that the test process itself is
never put under SCHED_FIFO, locked or frozen.  Then a node as a process:
``thread_priority`` and ``lock_memory`` reach every thread of it, and its
``/diagnostics`` says so, with the collector's pauses.
"""

import json
import os
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from ff_snap_ros import bringup
import pytest
from rosutil import Probe, spin, stop_process

CHILD = r'''
import gc, json, os, sys
from ff_snap_ros.nodes import scheduling
prio, lock = int(sys.argv[1]), sys.argv[2] == '1'
if len(sys.argv) > 3:
    os.setgid(65534)
    os.setuid(65534)            # nobody: no CAP_SYS_NICE, no CAP_IPC_LOCK
import threading
ev = threading.Event()
t = threading.Thread(target=ev.wait, daemon=True)
t.start()                       # a thread that exists before the request
state, problems = scheduling.apply(prio, lock)
policies = sorted({os.sched_getscheduler(int(tid))
                   for tid in os.listdir('/proc/self/task')})
late = threading.Thread(target=lambda: print(json.dumps(
    os.sched_getscheduler(0)), file=sys.stderr))
late.start(); late.join()      # a thread made afterwards inherits it
watch = scheduling.GcWatch()
watch.install()
gc.collect()
before = gc.get_freeze_count()
scheduling.freeze_startup()
print(json.dumps(dict(state=state, problems=problems, policies=policies,
                      fifo=os.SCHED_FIFO, gc=watch.values(),
                      frozen=gc.get_freeze_count() > before)))
ev.set()
'''


def _child(prio, lock, as_nobody=False):
    argv = [sys.executable, '-c', CHILD, str(prio), '1' if lock else '0']
    if as_nobody:
        argv.append('nobody')
    out = subprocess.run(argv, capture_output=True, text=True, timeout=60,
                         check=True)
    return json.loads(out.stdout), int(out.stderr.strip().splitlines()[-1])


def _may_set_fifo():
    try:
        out = subprocess.run(
            [sys.executable, '-c', 'import os; os.sched_setscheduler('
             '0, os.SCHED_FIFO, os.sched_param(1))'], capture_output=True,
            timeout=30)
    except OSError:
        return False
    return out.returncode == 0


def test_default_leaves_the_normal_scheduler():
    got, late = _child(0, False)
    assert got['state'] == {'scheduler': 'normal', 'memory_locked': False}
    assert got['problems'] == []
    assert got['fifo'] not in got['policies'] and late != got['fifo']
    # The collector: every pause measured, full ones apart; start-up frozen.
    assert got['gc']['gc_collections'] >= 1
    assert got['gc']['gc_full_collections'] >= 1
    assert got['frozen']


@pytest.mark.skipif(not _may_set_fifo(), reason='SCHED_FIFO not permitted')
def test_priority_reaches_every_thread_and_later_ones():
    got, late = _child(20, True)
    assert got['problems'] == []
    assert got['state'] == {'scheduler': 'SCHED_FIFO 20',
                            'memory_locked': True}
    assert got['policies'] == [got['fifo']]
    assert late == got['fifo']


WHILE = r'''
import json, os, threading
from ff_snap_ros.nodes import scheduling
ev = threading.Event()
t = threading.Thread(target=ev.wait, daemon=True)
t.start()
os.sched_setscheduler(t.native_id, os.SCHED_FIFO, os.sched_param(3))
def policies():
    return sorted({(os.sched_getscheduler(int(tid)),
                    os.sched_getparam(int(tid)).sched_priority)
                   for tid in os.listdir('/proc/self/task')})
with scheduling.while_fifo(20) as problems:
    inside = policies()
    late = threading.Thread(target=ev.wait, daemon=True)
    late.start()                # started under it: back to normal after
after = policies()
print(json.dumps(dict(problems=problems, inside=inside, after=after,
                      late=os.sched_getscheduler(late.native_id),
                      fifo=os.SCHED_FIFO, other=os.SCHED_OTHER)))
ev.set()
'''


@pytest.mark.skipif(not _may_set_fifo(), reason='SCHED_FIFO not permitted')
def test_while_fifo_gives_every_thread_its_policy_back():
    out = subprocess.run([sys.executable, '-c', WHILE], capture_output=True,
                         text=True, timeout=60, check=True)
    got = json.loads(out.stdout)
    assert got['problems'] == []
    assert got['inside'] == [[got['fifo'], 20]]
    # The main thread normal again, the other one FIFO 3 as it was.
    assert got['after'] == sorted([[got['other'], 0], [got['fifo'], 3]])
    assert got['late'] == got['other']


@pytest.mark.skipif(os.geteuid() != 0, reason='needs root to become nobody')
def test_a_refusal_is_said_and_the_process_runs_on():
    got, _ = _child(20, True, as_nobody=True)
    assert got['state'] == {'scheduler': 'normal', 'memory_locked': False}
    assert len(got['problems']) == 2
    assert 'SCHED_FIFO 20 refused' in got['problems'][0]
    assert 'mlockall refused' in got['problems'][1]


@pytest.mark.ros
@pytest.mark.skipif(not _may_set_fifo(), reason='SCHED_FIFO not permitted')
def test_a_node_process_runs_under_its_priority(ros, executor, sub_env,
                                                tmp_path):
    pfile = bringup.write_params_file(
        tmp_path / 'p.yaml', 'feedback_node',
        dict(thread_priority=15, lock_memory=True))
    proc = subprocess.Popen([bringup.executable('feedback_node'),
                             '--ros-args', '--params-file', str(pfile)],
                            env=sub_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        probe = Probe(ros[0])
        executor.add_node(probe)
        reports = probe.listen(DiagnosticArray, '/diagnostics', 10)
        spin(executor, lambda: any(s.hardware_id == '/feedback_node'
                                   for m in reports for s in m.status), 30)
        values = {kv.key: kv.value for m in reports for s in m.status
                  if s.hardware_id == '/feedback_node' for kv in s.values}
        assert values['scheduler'] == 'SCHED_FIFO 15'
        assert values['memory_locked'] == 'True'
        for key in ('gc_collections', 'gc_full_collections',
                    'gc_pauses_over_1ms', 'gc_pause_max_ms'):
            float(values[key])
        # Every thread of the process: the executor's and Fast DDS's.
        tids = os.listdir('/proc/%d/task' % proc.pid)
        assert len(tids) > 3
        for tid in tids:
            try:
                assert os.sched_getscheduler(int(tid)) == os.SCHED_FIFO, tid
                assert os.sched_getparam(int(tid)).sched_priority == 15
            except ProcessLookupError:
                pass                   # a thread that ended meanwhile
    finally:
        code = stop_process(proc)
        out = proc.stdout.read()
    assert code == 0, out
    # The summary line says under which scheduler it ran.
    assert 'SCHED_FIFO 15, gc pauses > 1 ms' in out, out


def _scheduler_of(executor, probe, reports, name):
    spin(executor, lambda: any(s.hardware_id == name for m in reports
                               for s in m.status), 60)
    return next({kv.key: kv.value for kv in s.values}['scheduler']
                for m in reports for s in m.status if s.hardware_id == name)


@pytest.mark.ros
@pytest.mark.skipif(not _may_set_fifo(), reason='SCHED_FIFO not permitted')
def test_the_default_priority_is_the_loops_in_real_time_as_a_process(
        ros, executor, sub_env, tmp_path):
    """
    thread_priority -1: the loop's priority as a real-time process only.

    A bare real-time plant and feedback_node run under SCHED_FIFO 80 and
    75; a lockstep plant, the logger and a node in this (the test's)
    process under the normal scheduler.
    """
    from ff_snap_ros.nodes.feedback_node import FeedbackNode
    probe = Probe(ros[0])
    executor.add_node(probe)
    reports = probe.listen(DiagnosticArray, '/diagnostics', 10)
    runs = [(['plant_simulator_node'], '/plant_simulator_node',
             'SCHED_FIFO 80'),
            (['feedback_node'], '/feedback_node', 'SCHED_FIFO 75'),
            (['plant_simulator_node', '--ros-args', '-p', 'mode:=lockstep',
              '-r', '__node:=lockstep_plant'], '/lockstep_plant', 'normal'),
            (['logger_node', '--ros-args', '-p',
              'output_dir:=%s' % tmp_path], '/logger_node', 'normal')]
    procs = [subprocess.Popen([bringup.executable(args[0])] + args[1:],
                              env=sub_env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.STDOUT) for args, _, _ in runs]
    try:
        for _, name, want in runs:
            assert _scheduler_of(executor, probe, reports, name) == want, name
        node = FeedbackNode(context=ros[0])
        try:
            assert node.scheduling['scheduler'] == 'normal'
        finally:
            node.destroy_node()
    finally:
        codes = [stop_process(p) for p in procs]
    assert codes == [0] * len(runs)
