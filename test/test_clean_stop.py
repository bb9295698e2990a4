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
A clean stop: SIGINT or SIGTERM to every node of a running loop.

The five nodes run as processes (``ros2 run`` resolution) in lockstep; in
the middle of the run every process gets the signal at once.  Each must
exit 0 with no traceback and no FATAL line, and the logger must have
written the run (bag, JSON).
"""

import json
import os
import signal
import subprocess
import sys
import time
import warnings

from ff_snap_ros import bringup
from ff_snap_ros.core import experiment
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _loop(domain_id, tmp_path, executor, realtime=False):
    """Return the paper move (50 repeats) and its loop as processes."""
    setup = experiment.paper_setup(
        move=dict(repeat=50),
        actuation_delay=experiment.realtime_delay() if realtime else 0.0)
    cfgs = bringup.node_configs(setup, 'mr', output_dir=str(tmp_path),
                                realtime=realtime)
    return setup, bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                                  executor=executor,
                                  workdir=str(tmp_path / 'w'))


@pytest.mark.parametrize('executor', ['events', 'single'])
@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_every_node_stops_cleanly_mid_run(domain_id, tmp_path, executor,
                                          sig):
    setup, b = _loop(domain_id, tmp_path, executor)
    with b:
        b.wait_for_graph(60)
        b.reset()
        start = b.watcher.periods
        b.call('/plant_simulator_node/start')
        assert b.spin_until(lambda: b.watcher.periods - start >= 100, 60)
        assert b.watcher.periods - start < setup.samples   # mid-run
        for proc, _ in b.procs.values():
            proc.send_signal(getattr(signal, sig))
        end = time.monotonic() + 30
        hung = {}
        for name, (proc, _) in b.procs.items():
            try:
                proc.wait(timeout=max(1.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                # Where is it?  The node runner dumps its stacks on USR1.
                proc.send_signal(signal.SIGUSR1)
                time.sleep(1.0)
                hung[name] = proc.pid
        codes = {name: proc.returncode
                 for name, (proc, _) in b.procs.items()}
        logs = {name: open(os.path.join(b.workdir, name + '.log'),
                           errors='replace').read()
                for name in b.procs}
    assert not hung, {name: logs[name][-6000:] for name in hung}
    for name, text in logs.items():
        if 'stop did not finish' in text:
            # The stop watchdog ended a teardown that hung inside rclpy
            # after the node had flushed (exit 0): said, not hidden.
            warnings.warn('%s: %s' % (name, text[-4000:]))
    for name, code in codes.items():
        assert code == 0, (name, code, logs[name][-2000:])
        assert 'Traceback' not in logs[name], (name, logs[name][-3000:])
        assert 'FATAL' not in logs[name], (name, logs[name][-3000:])
        # The one-line summary of the node's deadlines and counters.
        assert 'samples,' in logs[name] and 'missed' in logs[name], name
    summary = json.loads((tmp_path / 'mr.json').read_text())
    assert summary['samples'] >= 50 and summary['recording']['dropped'] == 0
    assert (tmp_path / 'mr' / 'metadata.yaml').exists()


@pytest.mark.parametrize('flushed', [True, False])
def test_a_stop_that_hangs_is_ended_with_its_stacks(flushed):
    """The stop watchdog: stacks, the stage, and a code that says forced."""
    code = ('from ff_snap_ros.nodes.common import _StopWatch\n'
            'import time\n'
            'w = _StopWatch(0.5)\n'
            'w.flushed = %r\n'
            'w.stage = "teardown (destroy_node)"\n'
            'w.start()\n'
            'time.sleep(30)\n' % flushed)
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, '-c', code], capture_output=True,
                         text=True, timeout=20)
    assert time.monotonic() - t0 < 15
    assert out.returncode == (3 if flushed else 1), out.stderr
    assert 'hung in teardown (destroy_node)' in out.stderr
    assert 'most recent call first' in out.stderr      # the stacks
    assert 'time.sleep' in out.stderr or '<string>' in out.stderr


def test_a_stop_that_hangs_holding_the_interpreter_lock_is_ended():
    """
    A teardown stuck in C code with the interpreter lock held still ends.

    The Python watchdog cannot run then; the backstop (the kernel's timer
    and faulthandler's C handler of its signal) prints the stacks and
    ends the process, killed by SIGALRM, shortly after the limit.  A
    catastrophic regular expression keeps the lock as rclpy's
    destroy_node was seen to.
    """
    code = ('from ff_snap_ros.nodes.common import _StopWatch\n'
            'import re\n'
            'w = _StopWatch(0.5)\n'
            'w.flushed = True\n'
            'w.start()\n'
            're.match(r"(a+)+$", "a" * 64 + "b")\n')
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, '-c', code], capture_output=True,
                         text=True, timeout=60)
    took = time.monotonic() - t0
    assert out.returncode == -signal.SIGALRM, out.stderr
    assert took < 0.5 + 2.0 + 10.0, took
    assert 'most recent call first' in out.stderr and 're/' in out.stderr


def _signal_while_blocked(block):
    """
    Run a stop watch (limit 0.5 s) whose main thread then runs ``block``.

    SIGINT goes to the process once ``block`` is about to run; returns the
    exit code, stderr and the seconds from the signal to the exit.
    """
    code = ('from ff_snap_ros.nodes.common import _StopWatch\n'
            'import os, re\n'
            'w = _StopWatch(0.5)\n'
            'w.listen()\n'
            'print("blocked", flush=True)\n' + block)
    proc = subprocess.Popen([sys.executable, '-c', code],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline() == 'blocked\n'
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err, time.monotonic() - t0


def test_a_signal_reaches_the_stop_while_the_main_thread_is_in_c():
    """
    A main thread blocked in C code, never back in Python: SIGINT still stops.

    A Python signal handler runs only when the main thread runs Python;
    the watch's own thread takes the signal (it is blocked in the others),
    begins the stop and ends the process at the limit: stacks, the stage,
    exit 1 (forced, nothing flushed).
    """
    code, err, took = _signal_while_blocked('r, _ = os.pipe()\n'
                                            'os.read(r, 1)\n')
    assert code == 1, err
    assert took < 0.5 + 10.0
    assert 'hung in spin' in err and 'most recent call first' in err


def test_the_interpreter_lock_held_before_the_signal_still_ends():
    """
    C code that keeps the interpreter lock from before the stop signal on.

    No Python thread can run, so none could arm anything at the signal:
    the backstop, re-armed by the signal thread while the node runs, ends
    the process within ``limit + STOP_BACKSTOP`` of the last time Python
    ran, with every stack, killed by SIGALRM.
    """
    code, err, took = _signal_while_blocked(
        're.match(r"(a+)+$", "a" * 64 + "b")\n')
    assert code == -signal.SIGALRM, err
    assert took < 0.5 + 2.0 + 10.0
    assert 'most recent call first' in err and 're/' in err


def test_an_orderly_stop_exits_0_and_a_second_signal_is_ignored(
        domain_id):
    """SIGINT, then SIGTERM during the stop: an orderly stop, exit 0."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.Popen([bringup.executable('feedback_node')], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert 'K:' in proc.stdout.readline()
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    assert 'samples,' in out and 'Traceback' not in out


def _blocks_sigint(pid):
    """Return whether process ``pid``'s main thread blocks SIGINT."""
    with open('/proc/%d/status' % pid) as f:
        mask = next(line for line in f if line.startswith('SigBlk:'))
    return bool(int(mask.split()[1], 16) >> (signal.SIGINT - 1) & 1)


def test_a_signal_while_the_node_loads_is_an_orderly_stop(domain_id):
    """
    SIGINT while the node's modules still load: held, then served, exit 0.

    The signal comes once the import holds it, long before the node is
    built; Python's own handler would have raised KeyboardInterrupt in
    the import (lost, when in a callback whose exceptions it ignores).
    """
    from ff_snap_ros import nodes
    assert set(nodes.NODE_SCRIPTS) == set(bringup.NODES)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.Popen([bringup.executable('feedback_node')], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    end = time.monotonic() + 30
    while not _blocks_sigint(proc.pid) and time.monotonic() < end:
        time.sleep(0.001)
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 0, out
    assert 'KeyboardInterrupt' not in out and 'samples,' in out


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_one_node_stops_at_once_while_the_loop_runs_on(domain_id, tmp_path,
                                                       executor):
    """
    SIGINT to one node of a running real-time loop: it stops, on its own.

    The others go on publishing at 200 Hz, so its executor is never idle
    (rclpy 7.1.6's EventsExecutor then ignores a spin's timeout; the
    runner's own timer brings it back to the stop flag).  Unloaded it takes
    well under a second; the bound is a hang guard only (a loaded 2-core
    CI machine is slow, not stuck), and the stop watchdog must not have
    ended it.
    """
    _, b = _loop(domain_id, tmp_path, executor, realtime=True)
    with b:
        b.wait_for_graph(60)
        b.reset()
        start = b.watcher.periods
        assert b.spin_until(lambda: b.watcher.periods - start >= 200, 60)
        for name in ('trajectory_node', 'feedback_node'):
            proc, _ = b.procs[name]
            t0 = time.monotonic()
            proc.send_signal(signal.SIGINT)
            while proc.poll() is None and time.monotonic() - t0 < 30:
                b.spin_until(lambda: False, 0.05)
            took = time.monotonic() - t0
            assert proc.returncode == 0, (name, proc.returncode, took)
            assert took < 10.0, (name, took)            # a hang guard
            log = open(os.path.join(b.workdir, name + '.log'),
                       errors='replace').read()
            assert 'stop did not finish' not in log and 'samples,' in log


def test_spin_while_returns_under_a_steady_stream(domain_id):
    """
    A chain of messages that never lets the executor idle.

    The spin must end when told (after 0.5 s), with the chain still going:
    a message in flight when it returned, so the executor was never idle
    and its own timeout could not have ended the spin.  How many messages
    went round in 0.5 s is machine speed, not structure.
    """
    import rclpy
    import threading
    from ff_snap_ros.nodes.common import make_executor, spin_until, spin_while
    from rclpy.node import Node
    from std_msgs.msg import Empty
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = ex = None
    try:
        node = Node('stream', context=ctx)
        ex = make_executor('events', context=ctx)
        ex.add_node(node)
        pub = node.create_publisher(Empty, 'chain', 10)
        count = [0]

        def again(msg):
            count[0] += 1
            pub.publish(msg)
        node.create_subscription(Empty, 'chain', again, 10)
        stop = threading.Event()
        threading.Timer(0.5, stop.set).start()
        t0 = time.monotonic()
        pub.publish(Empty())
        spin_while(ex, node, lambda: not stop.is_set(), period=0.1)
        took = time.monotonic() - t0
        at_return = count[0]
        assert at_return > 0 and 0.45 <= took < 10.0, (at_return, took)
        # The stream still ran when the spin returned: the chain goes on.
        assert spin_until(ex, lambda: count[0] > at_return, 30.0), (
            at_return, took)
    finally:
        if ex is not None:
            ex.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
