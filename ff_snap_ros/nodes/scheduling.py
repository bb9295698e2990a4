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
The operating system's side of real time: scheduling, memory, collector.

What ros2_control's ``ros2_control_node`` offers its control thread, for a
node of this loop:

* ``thread_priority`` > 0 puts every thread of the process under
  ``SCHED_FIFO`` at that priority -- the executor's and the middleware's
  receive threads alike, since a sample reaches the callback through both
  -- and threads created later inherit it.  0 leaves the normal
  scheduler.  The default, -1, is the loop's own priority
  (:data:`PRIORITIES`) for a node that runs in real time as its own
  process (``ros2 run``), as a robot's loop runs: on the normal scheduler
  a loaded machine delays commands past their instant; 0 in lockstep, on
  sim time, for the logger and for a node in a process of many
  (bringup's, a test's), which the node does not own.  A refusal (no
  ``CAP_SYS_NICE`` or ``rtprio`` limit) is logged and reported on
  ``/diagnostics``; the node runs on.
* ``lock_memory`` locks the process's pages in RAM (``mlockall``), so that
  no page fault stalls a period.
* The cyclic garbage collector: the node runner freezes what exists after
  start-up (``gc.freeze``), so that a full collection no longer walks the
  ~80 000 objects of rclpy, numpy and scipy (50-60 ms on the machine of
  2026-12-15: ten periods), and :class:`GcWatch` measures every pause,
  reported on ``/diagnostics`` beside the deadlines.

Nothing here is numerics; it is no part of :mod:`ff_snap_ros.core`.
"""

import contextlib
import ctypes
import ctypes.util
import gc
import os
import time

from ff_snap_ros.nodes.parameters import Param

__all__ = ['GC_WATCH', 'GcWatch', 'PRIORITIES', 'SCHEDULING', 'apply',
           'as_process', 'freeze_startup', 'priority_for', 'while_fifo']

#: ``SCHED_FIFO`` priorities for the loop in real time (the nodes' own
#: default as processes; ``bringup.node_configs(thread_priority=
#: PRIORITIES)``; bench/bench_realtime.py): the plant highest, since it
#: stands for hardware that never waits for a computer; then feedback, the
#: y -> u path, the one deadline of a sample; then feedforward and the
#: trajectory, which send blocks ahead of need (the preview) and can wait.
#: With feedforward above feedback, a block's burst of work (PTC: eight
#: samples' matrix exponentials at once) held feedback past D: 0.8 % late
#: commands at 1 joint; below it, none (docs/realtime.md).  ros2_control's
#: controller manager takes 50.
PRIORITIES = {'plant_simulator_node': 80, 'feedback_node': 75,
              'feedforward_node': 72, 'trajectory_node': 70}

#: The scheduling parameters every node has (ros2_control's names).
SCHEDULING = (
    Param('thread_priority', -1, 'SCHED_FIFO priority of every thread of '
          "the node's process (1-99; 0: the normal scheduler; -1: the "
          "loop's own priority, plant 80, feedback 75, feedforward 72, "
          'trajectory 70, when the node runs in real time as its own process, '
          'else 0). Needs CAP_SYS_NICE or an rtprio limit; refused, it is '
          'logged and reported on /diagnostics.', low=-1, high=99),
    Param('lock_memory', False, "Lock the process's memory in RAM "
          '(mlockall) so no page fault stalls a period; needs '
          'CAP_IPC_LOCK or a memlock limit.'),
)

_MCL_CURRENT, _MCL_FUTURE = 1, 2

#: Whether this process is one node's own (set by the node runner).
_OWN_PROCESS = [False]


def as_process():
    """Say that this process runs one node (``ros2 run``; the runner)."""
    _OWN_PROCESS[0] = True


def priority_for(name, requested, realtime):
    """
    Return the priority to apply: ``requested``, or the default's (-1).

    The default is :data:`PRIORITIES` of node ``name`` when it runs in
    real time (``realtime``) in a process of its own, else 0.
    """
    if requested >= 0:
        return requested
    return PRIORITIES.get(name, 0) if realtime and _OWN_PROCESS[0] else 0


def apply(thread_priority, lock_memory):
    """
    Apply the scheduling parameters to this process.

    Returns ``(state, problems)``: ``state`` is ``{'scheduler': ...,
    'memory_locked': ...}`` as it now is, ``problems`` a list of
    sentences for each request the system refused (empty when all took).
    """
    problems = []
    if thread_priority > 0:
        param = os.sched_param(int(thread_priority))
        for tid in _threads():
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except ProcessLookupError:
                pass                  # a thread that ended meanwhile
            except OSError as exc:
                problems.append('SCHED_FIFO %d refused: %s (needs '
                                'CAP_SYS_NICE or an rtprio limit)'
                                % (thread_priority, exc.strerror))
                break
    if lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library('c'), use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            problems.append('mlockall refused: %s (needs CAP_IPC_LOCK or '
                            'a memlock limit)'
                            % os.strerror(ctypes.get_errno()))
    return state(), problems


def state():
    """Return this thread's scheduler and whether memory is locked."""
    policy = os.sched_getscheduler(0)
    if policy == os.SCHED_FIFO:
        scheduler = 'SCHED_FIFO %d' % os.sched_getparam(0).sched_priority
    else:
        scheduler = 'normal'
    return {'scheduler': scheduler, 'memory_locked': _locked_kb() > 0}


@contextlib.contextmanager
def while_fifo(thread_priority):
    """
    Run every thread of this process under ``SCHED_FIFO`` for a while.

    For a supervisor that shares its process with others (a test, an
    application): the threads there on entry, and those started meanwhile
    (they inherit it), run at ``thread_priority``; on exit each thread
    gets back the policy it had (a new one the normal scheduler).  Yields
    the problems of :func:`apply` (empty when it took); 0 does nothing.
    """
    before = {}
    for tid in _threads():
        try:
            before[tid] = (os.sched_getscheduler(tid),
                           os.sched_getparam(tid))
        except OSError:
            pass
    problems = apply(thread_priority, False)[1] if thread_priority > 0 \
        else []
    try:
        yield problems
    finally:
        if thread_priority > 0:
            for tid in _threads():
                policy, param = before.get(tid, (os.SCHED_OTHER,
                                                 os.sched_param(0)))
                try:
                    os.sched_setscheduler(tid, policy, param)
                except OSError:
                    pass              # a thread that ended meanwhile


def _threads():
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def _locked_kb():
    try:
        with open('/proc/self/status') as f:
            for line in f:
                if line.startswith('VmLck:'):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


class GcWatch:
    """
    Every pause of the cyclic garbage collector, measured.

    Installed once per process (:meth:`install`, idempotent); O(1) per
    collection.  ``max_ms`` is the longest pause, ``over_1ms`` how many
    exceeded a millisecond, ``full`` how many were full (generation 2).
    """

    def __init__(self):
        self.collections = 0
        self.full = 0
        self.over_1ms = 0
        self.max_ms = 0.0
        self.installed = False
        self._t0 = None

    def reset(self):
        """Forget the pauses so far (the start-up's own collection)."""
        self.collections = self.full = self.over_1ms = 0
        self.max_ms = 0.0

    def install(self):
        """Start measuring (once per process)."""
        if not self.installed:
            gc.callbacks.append(self._callback)
            self.installed = True

    def _callback(self, phase, info):
        if phase == 'start':
            self._t0 = time.perf_counter()
            return
        if self._t0 is None:
            return
        ms = 1e3 * (time.perf_counter() - self._t0)
        self._t0 = None
        self.collections += 1
        if info.get('generation') == 2:
            self.full += 1
        if ms > 1.0:
            self.over_1ms += 1
        if ms > self.max_ms:
            self.max_ms = ms

    def values(self):
        """Return the figures for /diagnostics."""
        return {'gc_collections': self.collections,
                'gc_full_collections': self.full,
                'gc_pauses_over_1ms': self.over_1ms,
                'gc_pause_max_ms': self.max_ms}


#: The process's collector watch (installed by the first loop node).
GC_WATCH = GcWatch()


def freeze_startup():
    """
    Move every object alive now out of the collector's reach.

    Called by the node runner once the node is built: modules, the node
    and its tables live for the whole process, so collections (full ones
    above all) need not walk them again and again.  The pauses measured
    so far (this collection's among them) are forgotten.
    """
    gc.collect()
    gc.freeze()
    GC_WATCH.reset()
