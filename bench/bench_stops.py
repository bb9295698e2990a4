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
Many stops in a row: every stop bounded, its exit code truthful.

Each round starts plant_simulator_node (real time) and feedback_node as
processes on one domain, waits until both are on the graph, lets them
exchange measurements and commands for ``--run`` seconds, sends both
SIGINT and records how long each took to exit and with which code.  A
stop that hangs is ended by the stop watchdog (``nodes.common._StopWatch``)
within its limit plus the backstop; its stderr holds the stacks.  Each
stop is counted as ``orderly`` (exit 0), ``forced`` (ended by the
watchdog, exit 1 or 3, or by the backstop, killed by SIGALRM; with the
stacks), ``hung`` (still alive ``HUNG`` seconds after the signal:
killed) or ``other`` (any other exit).

    python bench/bench_stops.py [--count 100] [--run 3.0] [--json [PATH]]
"""

import argparse
import collections
import os
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, report  # noqa: E402
from ff_snap_ros import bringup  # noqa: E402
import rclpy  # noqa: E402

NODES = (('plant_simulator_node', ['-p', 'mode:=realtime']),
         ('feedback_node', []))

#: A node still alive this long after the signal hung [s]: it is killed.
HUNG = 60.0


def kind(code, err):
    """Return what one stop was: orderly, forced, hung or other."""
    if code is None:
        return 'hung'
    if code == 0:
        return 'orderly'
    if code in (1, 3) and 'stop did not finish' in err or \
            code == -signal.SIGALRM and 'most recent call first' in err:
        return 'forced'
    return 'other'


#: A round whose nodes are not on the graph this long after their start
#: is signalled anyway [s] (a machine so loaded that start-up takes that).
START_LIMIT = 120.0


def wait_for_nodes(probe, names, namespace):
    """Return once every node of ``names`` is on the graph (or the limit)."""
    want = {(name, namespace) for name in names}
    end = time.monotonic() + START_LIMIT
    while time.monotonic() < end and \
            not want <= set(probe.get_node_names_and_namespaces()):
        time.sleep(0.05)


def one_round(probe, domain_id, run_s, n):
    """Start, run, SIGINT; return {node: (exit code, stop seconds, kind)}."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    # A namespace of its own per round: the graph still lists the nodes
    # of the rounds before for a while (until their leases run out).
    ns = '/round_%d' % n
    procs = {name: subprocess.Popen(
        [bringup.executable(name), '--ros-args', '-r', '__ns:=' + ns] + args,
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True) for name, args in NODES}
    # The stop of running nodes: the signal once both are up (a signal in
    # a node's first moments, before its package is imported, is Python's
    # KeyboardInterrupt), then the run.
    wait_for_nodes(probe, procs, ns)
    time.sleep(run_s)
    t0 = time.monotonic()
    for p in procs.values():
        p.send_signal(signal.SIGINT)
    out = {}
    for name, p in procs.items():
        try:
            _, err = p.communicate(timeout=HUNG)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
            out[name] = (None, time.monotonic() - t0, 'hung')
            continue
        out[name] = (p.returncode, time.monotonic() - t0,
                     kind(p.returncode, err))
        if out[name][2] != 'orderly':
            # The stacks and the stage, for the record.
            print('--- %s: %s, exit %s ---\n%s' % (name, out[name][2],
                                                   p.returncode, err[-4000:]),
                  file=sys.stderr, flush=True)
    return out


def main(argv=None):
    """Run the rounds; print the counts and record them."""
    p = argparse.ArgumentParser(prog='bench_stops')
    p.add_argument('--count', type=int, default=100,
                   help='rounds (two stops each)')
    p.add_argument('--run', type=float, default=3.0,
                   help='seconds the nodes run before the signal (long '
                   'enough that both are up on a loaded machine)')
    p.add_argument('--domain-id', type=int, default=88)
    json_option(p, 'stops')
    args = p.parse_args(argv)
    codes = collections.Counter()
    kinds = collections.Counter()
    worst = collections.defaultdict(float)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rclpy.init(domain_id=args.domain_id)
    probe = rclpy.create_node('bench_stops_probe')
    for n in range(args.count):
        stops = one_round(probe, args.domain_id, args.run, n)
        for name, (code, took, what) in stops.items():
            codes[(name, code)] += 1
            kinds[what] += 1
            worst[name] = max(worst[name], took)
    res = {'machine': machine(), 'count': args.count, 'run_s': args.run,
           'stops': dict((k, kinds[k]) for k in ('orderly', 'forced',
                                                 'hung', 'other')),
           'exit_codes': {'%s=%s' % k: v
                          for k, v in sorted(codes.items(), key=str)},
           'slowest_stop_s': dict(worst)}
    probe.destroy_node()
    rclpy.try_shutdown()
    report(args.json, res, lambda r: print(
        '%s\n%d rounds, %d stops: %s; exit codes %s; slowest stop [s]: %s'
        % (r['machine'], r['count'], sum(r['stops'].values()), r['stops'],
           r['exit_codes'], {k: round(v, 2) for k, v in
                             r['slowest_stop_s'].items()})))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
