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
processes on one domain, lets them exchange measurements and commands
for ``--run`` seconds, sends both SIGINT and records how long each took
to exit and with which code.  A stop that hangs is ended by the stop
watchdog (``nodes.common._StopWatch``) within its limit plus the backstop;
its stderr holds the stacks.

    python bench/bench_stops.py [--count 200] [--run 1.0] [--json [PATH]]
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

NODES = (('plant_simulator_node', ['-p', 'mode:=realtime']),
         ('feedback_node', []))


def one_round(domain_id, run_s):
    """Start, run, SIGINT; return {node: (exit code, stop seconds, hung)}."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    procs = {name: subprocess.Popen(
        [bringup.executable(name), '--ros-args'] + args, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for name, args in NODES}
    time.sleep(run_s)
    t0 = time.monotonic()
    for p in procs.values():
        p.send_signal(signal.SIGINT)
    out = {}
    for name, p in procs.items():
        try:
            _, err = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
            out[name] = (None, time.monotonic() - t0, True)
            continue
        out[name] = (p.returncode, time.monotonic() - t0,
                     'stop did not finish' in err or 'Timeout (' in err)
    return out


def main(argv=None):
    """Run the rounds; print the counts and record them."""
    p = argparse.ArgumentParser(prog='bench_stops')
    p.add_argument('--count', type=int, default=200)
    p.add_argument('--run', type=float, default=1.0)
    p.add_argument('--domain-id', type=int, default=88)
    json_option(p, 'stops')
    args = p.parse_args(argv)
    codes = collections.Counter()
    hung = collections.Counter()
    worst = collections.defaultdict(float)
    for _ in range(args.count):
        stops = one_round(args.domain_id, args.run)
        for name, (code, took, h) in stops.items():
            codes[(name, code)] += 1
            hung[name] += int(h)
            worst[name] = max(worst[name], took)
    res = {'machine': machine(), 'count': args.count,
           'exit_codes': {'%s=%s' % k: v
                          for k, v in sorted(codes.items(), key=str)},
           'hung': dict(hung), 'slowest_stop_s': dict(worst)}
    report(args.json, res, lambda r: print(
        '%s\n%d rounds: exit codes %s; stops that hung and were ended: %s; '
        'slowest stop [s]: %s' % (r['machine'], r['count'], r['exit_codes'],
                                  r['hung'], {k: round(v, 2) for k, v in
                                              r['slowest_stop_s'].items()})))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
