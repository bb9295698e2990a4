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

"""Shared glue of the nodes: parameters, QoS, executors and ``main()``."""

import os
import signal
import sys

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)

from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.nodes import command_line
from ff_snap_ros.nodes import scheduling

__all__ = ['DATA_QOS', 'EVENTS_QOS', 'GOAL_QOS', 'INPUT_QOS', 'STATUS_QOS',
           'drain', 'make_executor', 'matched_endpoints', 'result', 'run',
           'spin_until', 'spin_while']

#: The loop's own topics: reliable, keep-last 1000 and transient-local, so
#: that no sample of the lockstep loop is lost -- not one published before a
#: reader and writer have finished matching (discovery is asynchronous),
#: which a late reader then still receives, nor one a reader outside the
#: loop (the logger) takes late: the lockstep loop does not wait for it, and
#: a reliable keep-last writer drops what a reader has not acknowledged once
#: its history is full (200 was too few: a logger on a loaded 2-core machine
#: fell more than 200 samples behind after a plant restart).  Readers with
#: the default (volatile) QoS are compatible with these writers.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: For inputs from other stacks (effort commands): volatile, so that every
#: publisher, whatever its durability, is compatible.
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

#: Runtime goals in (trajectory_node ``goal``): reliable, volatile (any
#: publisher is compatible) and a short queue: a goal is planned right
#: after the next tick, so a burst beyond this depth is dropped by DDS.
GOAL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

#: ``goal_status`` as an action server publishes it (rcl_action's status
#: QoS): reliable, transient-local, depth 1, so a late reader gets it.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: ``goal_events``: every change, the last 100 kept for late readers.
EVENTS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

_INFRA_TOPICS = ('/rosout', '/parameter_events', '/clock', '/diagnostics')


def matched_endpoints(node):
    """
    Report how many peers each of a node's loop endpoints has matched.

    Returns ``{'pub': {topic: matched readers}, 'sub': {topic: matched
    writers}}`` for every publisher and subscription except the ROS
    infrastructure topics (``/rosout``, ``/parameter_events``, ``/clock``).
    Matching is per reader-writer pair and asynchronous; unlike the graph
    (``count_subscribers``), these counts say that samples will flow.
    """
    return {
        'pub': {p.topic_name: p.get_subscription_count()
                for p in node.publishers
                if p.topic_name not in _INFRA_TOPICS},
        'sub': {s.topic_name: s.get_publisher_count()
                for s in node.subscriptions
                if s.topic_name not in _INFRA_TOPICS},
    }


def result(ok, reason=''):
    """Return a SetParametersResult."""
    return SetParametersResult(successful=bool(ok), reason=reason)


def make_executor(kind='events', context=None):
    """
    Create an executor: ``'events'`` (EventsExecutor) or ``'single'``.

    EventsExecutor is about 5x faster here; in rclpy 7.1.6 it only fires
    timers when every spin call has a finite timeout, so always spin it
    through :func:`spin_until` or ``spin_once(timeout_sec=...)``.
    """
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return rclpy.executors.SingleThreadedExecutor(context=context)
    raise ValueError("executor must be 'events' or 'single', got %r"
                     % (kind,))


def spin_until(executor, done, timeout, step=0.05):
    """
    Spin with finite timeouts until ``done()`` or ``timeout`` seconds.

    Returns ``done()``.
    """
    import time
    end = time.monotonic() + timeout
    while not done():
        left = end - time.monotonic()
        if left <= 0:
            break
        executor.spin_once(timeout_sec=min(step, left))
    return done()


def spin_while(executor, node, keep_going, period=0.1, until=None,
               tick=None):
    """
    Spin in the executor's own loop while ``keep_going()`` is true.

    The events go through the executor's loop (in C++ for the
    EventsExecutor), not one ``spin_once`` call from Python per event: in
    the lockstep loop that is about a quarter of the wall time.  But the
    EventsExecutor of rclpy 7.1.6 honours the timeout of
    ``spin_until_future_complete`` only while idle: under a steady stream
    of messages it never returns (measured: a 0.5 s spin returned after
    the whole 3.8 s run).  It does interleave timer events, so a steady-
    clock timer on ``node`` calls ``tick()`` (if given) every ``period``
    seconds and ends the spin once ``keep_going()`` is false; a callback
    that completes the future ``until`` ends it at once.
    """
    from rclpy.clock import Clock, ClockType
    from rclpy.task import Future
    done = Future() if until is None else until

    def check():
        if tick is not None:
            tick()
        if not keep_going() and not done.done():
            done.set_result(None)
    timer = node.create_timer(period, check,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        while keep_going() and not done.done():
            executor.spin_until_future_complete(done, timeout_sec=period)
    finally:
        node.destroy_timer(timer)


def drain(node, executor):
    """
    Take in what is still queued before a node stops.

    A node with ``DRAIN_ON_STOP = s`` (the logger) keeps spinning after the
    stop signal until its ``received`` count has not grown for 0.1 s, or
    for ``s`` seconds at most, so the messages already delivered to it
    when the loop stopped are recorded too.
    """
    import time
    limit = getattr(node, 'DRAIN_ON_STOP', 0.0)
    if not limit:
        return
    end = time.monotonic() + limit
    last, quiet = getattr(node, 'received', 0), time.monotonic()
    while time.monotonic() < end and time.monotonic() - quiet < 0.1:
        executor.spin_once(timeout_sec=0.02)
        now = getattr(node, 'received', 0)
        if now != last:
            last, quiet = now, time.monotonic()


#: Seconds a node may take to stop after SIGINT/SIGTERM (drain included)
#: before the stop watchdog dumps the stacks and ends the process; a node
#: class may set its own ``STOP_LIMIT`` (the logger writes its files).
STOP_LIMIT = 10.0

#: After the stop limit, the time the Python watchdog has before the
#: backstop that needs no interpreter lock ends the process [s].
STOP_BACKSTOP = 2.0

#: How often the signal thread re-arms the backstop while the node runs [s].
STOP_REARM = 1.0

#: Exit code of a stop the watchdog forced before the node had flushed its
#: data.
STOP_FORCED = 1

#: Exit code of a stop the watchdog forced in rclpy's teardown, after the
#: node had flushed its data and printed its summary.
STOP_FORCED_FLUSHED = 3

#: The backstop's signal: the process ends killed by it (exit status
#: 128 + 14 = 142 in a shell, -14 for Python's subprocess).
STOP_BACKSTOP_SIGNAL = signal.SIGALRM

#: The stop signals.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _StopWatch:
    """
    Take the stop signals and bound the time from one to the process's end.

    The signals are taken by a thread of their own (:meth:`listen`: they
    are blocked in every other thread, and this one waits for them with
    ``sigtimedwait``), not by a Python handler, which runs only when the
    main thread runs Python: a main thread blocked in C code (an executor
    that never returns) would never see the signal, and the process would
    live on.  The runner names each stage of its stop (``spin``,
    ``drain``, ``flush``, ``teardown``).  If the stop takes longer than
    ``limit`` seconds, every thread's stack is printed, then one line says
    in which stage it hung, and the process ends: with
    :data:`STOP_FORCED_FLUSHED` (3) if the node had already flushed its
    data and printed its summary (only rclpy's own teardown hung), else
    :data:`STOP_FORCED` (1); an orderly stop exits 0.  A stop that never
    ends is worse than either.

    That thread needs the interpreter lock, and C code that keeps it (seen
    in rclpy's destroy_node, about one stop in 20) holds it off.  So a
    backstop needs none: a real-time interval timer of the kernel
    (``setitimer``), whose signal (:data:`STOP_BACKSTOP_SIGNAL`) prints
    every thread's stack from faulthandler's C handler and then ends the
    process with the signal's default action.  At the stop it is set to
    ``limit + STOP_BACKSTOP`` seconds; while the node runs, the signal
    thread sets it to that bound every :data:`STOP_REARM` seconds (a
    system call, about 2 us), so that also a lock held since before the
    signal (when no Python runs, nothing could be armed at the signal)
    ends the process that long after Python last ran: a process in which
    no Python thread has run for ``limit + STOP_BACKSTOP`` seconds is
    ended with its stacks, at a stop or not.  So is one frozen that long
    by ``SIGSTOP`` or a debugger, when it resumes; Ctrl-Z (``SIGTSTP``)
    is taken by the thread, which disarms the timer while the process is
    stopped.
    """

    def __init__(self, limit):
        import faulthandler
        import threading
        faulthandler.register(STOP_BACKSTOP_SIGNAL, all_threads=True,
                              chain=True)
        self.limit = limit
        self.stage = 'spin'
        self.flushed = False
        self.stop = threading.Event()         # the stop has begun
        self._done = threading.Event()        # ... and ended in time
        self._lock = threading.Lock()
        self._deadline = None
        self._thread = None
        self._mask = None

    def listen(self):
        """
        Take the stop signals in a thread of their own, from now on.

        Call it from the main thread before any other thread runs Python
        or exists (before ``rclpy.init``): the threads made later inherit
        the blocked signals.
        """
        import threading
        self._mask = signal.pthread_sigmask(signal.SIG_BLOCK, _WATCHED)
        self._arm(self.limit + STOP_BACKSTOP)
        self._thread = threading.Thread(target=self._listen, daemon=True,
                                        name='ff_snap_stop_watch')
        self._thread.start()

    def start(self):
        """Begin the stop (at the stop signal; idempotent): bound it."""
        import threading
        import time
        with self._lock:
            if self.stop.is_set():
                return
            self.stop.set()
            self._deadline = time.monotonic() + self.limit
            self._arm(self.limit + STOP_BACKSTOP)
        if self._thread is None:
            # No signal thread (a watch made without listen()).
            self._thread = threading.Thread(target=self._watch, daemon=True,
                                            name='ff_snap_stop_watch')
            self._thread.start()

    def done(self):
        """Say that the stop finished in time; give the signals back."""
        self._done.set()
        self._arm(0.0)
        if self._mask is not None:
            # A signal that came during the stop is ignored.
            while signal.sigtimedwait(STOP_SIGNALS, 0) is not None:
                pass
            signal.pthread_sigmask(signal.SIG_SETMASK, self._mask)
            self._mask = None

    @staticmethod
    def _arm(seconds):
        """Set the backstop to end the process in ``seconds`` (0: off)."""
        signal.setitimer(signal.ITIMER_REAL, seconds)

    def _listen(self):
        while not self.stop.is_set():
            got = signal.sigtimedwait(_WATCHED, STOP_REARM)
            with self._lock:
                if self.stop.is_set():
                    break
                if got is not None and got.si_signo == signal.SIGTSTP:
                    self._arm(0.0)
                    os.kill(os.getpid(), signal.SIGSTOP)
                self._arm(self.limit + STOP_BACKSTOP)
            if got is not None and got.si_signo in STOP_SIGNALS:
                self.start()
        self._watch()

    def _watch(self):
        import faulthandler
        import time
        if self._done.wait(max(0.0, self._deadline - time.monotonic())):
            return
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        code = STOP_FORCED_FLUSHED if self.flushed else STOP_FORCED
        print('[%s] stop did not finish within %.0f s: hung in %s (stacks '
              'above); %s; exiting with code %d'
              % ('WARN' if self.flushed else 'ERROR', self.limit, self.stage,
                 'the node had flushed its data and printed its summary'
                 if self.flushed else 'its data may not have been flushed',
                 code), file=sys.stderr, flush=True)
        os._exit(code)


#: What the signal thread takes: the stop signals and Ctrl-Z.
_WATCHED = STOP_SIGNALS + (signal.SIGTSTP,)


def run(node_factory, args=None):
    """
    Run a node with the Jazzy ``main()`` idiom and finite-timeout spins.

    The executor is EventsExecutor unless ``FF_SNAP_EXECUTOR=single``.

    A :class:`ff_snap_ros.core.errors.ConfigurationError` at start-up
    (invalid parameters; a params file or a ``-p`` that nothing would read:
    :mod:`.command_line`) is printed with its reason and exits 2; any other
    exception is a bug and propagates with its traceback.

    Stopping.  SIGINT (Ctrl-C) and SIGTERM only set a flag; the spin loop
    (0.1 s spins) then leaves, the node's ``shutdown()`` flushes its data
    and prints its summary while the context is still valid, the node is
    destroyed and rclpy shut down: exit code 0, no callback ever runs on a
    context that is going away.  (rclpy's own signal handler shuts the
    context down under the executor, which made callbacks fail with FATAL
    lines and tracebacks.)  A thread of its own takes the signals, so a
    main thread blocked in C code stops too; a second one is ignored.
    After :data:`STOP_LIMIT` seconds a watchdog prints the stacks and
    ends the process with 1 or 3, a forced stop (:class:`_StopWatch`).

    ``kill -USR1 <pid>`` prints every thread's Python stack to stderr and
    the node runs on: the way to see where a node that seems stuck is.
    """
    from rclpy.signals import SignalHandlerOptions
    watch = _StopWatch(STOP_LIMIT)
    previous = _catch_signals(watch)
    watch.listen()
    stop = watch.stop
    node = None
    executor = None
    code = 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        scheduling.as_process()
        node = node_factory()
        command_line.check(node, sys.argv if args is None else args)
        scheduling.freeze_startup()
        watch.limit = getattr(node, 'STOP_LIMIT', STOP_LIMIT)
        executor = make_executor(os.environ.get('FF_SNAP_EXECUTOR',
                                                'events'))
        executor.add_node(node)
        spin_while(executor, node,
                   lambda: not stop.is_set() and rclpy.ok())
        watch.stage = 'drain'
        drain(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigurationError as exc:
        print('[ERROR] %s: invalid parameters: %s'
              % (getattr(node_factory, '__name__', 'node'), exc),
              file=sys.stderr)
        code = 2
        if node is not None:
            # Built, then refused (the command line): no run, no summary.
            node.abandon()
    finally:
        _stop(node, executor, watch, previous)
    return code


def _catch_signals(watch):
    """
    Make SIGINT and SIGTERM begin the stop, SIGUSR1 print the stacks.

    The handler is for a thread that does not block the stop signals (one
    made before :meth:`_StopWatch.listen`); the others leave them to the
    watch's own thread.  Returns the handlers replaced, for :func:`_stop`
    to put back.
    """
    import faulthandler

    def on_signal(signum, frame):
        watch.start()
    previous = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    return previous


def _stop(node, executor, watch, previous):
    """Flush and tear down a node of :func:`run`, bounded by ``watch``."""
    for sig in previous:
        signal.signal(sig, signal.SIG_IGN)
    watch.start()                 # the stop is bounded from here on
    if node is not None:
        watch.stage = 'flush'
        hook = getattr(node, 'shutdown', None)
        if hook is not None:
            hook()
        watch.flushed = True
    # rclpy's own order (ros2/examples): the executor is shut down
    # before its nodes are destroyed.  A stop in CI once hung for good
    # in destroy_node (rclpy's destroy_when_not_in_use, holding the
    # interpreter lock, so that the watchdog thread could not run
    # either) after remove_node with the executor still alive.
    if executor is not None:
        watch.stage = 'teardown (executor.shutdown)'
        executor.shutdown()
    if node is not None:
        watch.stage = 'teardown (destroy_node)'
        node.destroy_node()
    watch.stage = 'teardown (rclpy shutdown)'
    rclpy.try_shutdown()
    watch.done()
    for sig, handler in previous.items():
        signal.signal(sig, handler)
