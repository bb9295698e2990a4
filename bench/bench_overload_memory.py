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
Memory of an overloaded subscriber, per executor.

Why a node's memory grows when it cannot keep up (at Ts = 1 ms
trajectory_node grew about 1 MB/s, the plant 0.6 MB/s).  A publisher
process sends ``--rate`` messages a second on a keep-last (depth 10)
topic to a subscriber whose callback takes ``--cost`` seconds, so that
it serves fewer than it gets.  The subscriber's RSS is sampled while the
overload lasts, once with rclpy's EventsExecutor (the nodes' default)
and once with the SingleThreadedExecutor (``FF_SNAP_EXECUTOR=single``).

    python bench/bench_overload_memory.py [--seconds 20] [--rate 2000]
        [--cost 0.002] [--json [PATH]]

``--json`` records the result (bench/results/overload-memory.json; ``-``
prints the JSON instead).

What it shows here: the DDS history stays bounded by its depth, but the
EventsExecutor queues one event per arriving message, also for the
messages the history has already replaced, and serves them one by one;
the queue grows with the overload.  The wait set of the
SingleThreadedExecutor has no such queue.
"""

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, report, rss_mb  # noqa: E402


def _publish(domain_id, seconds, rate, start, sent):
    import rclpy
    from std_msgs.msg import Float64MultiArray
    rclpy.init(domain_id=domain_id)
    node = rclpy.create_node('overload_publisher')
    pub = node.create_publisher(Float64MultiArray, 'overload', 10)
    give_up = time.monotonic() + 30.0
    while pub.get_subscription_count() == 0:
        if time.monotonic() > give_up:
            raise SystemExit('no subscriber matched in 30 s')
        time.sleep(0.01)
    start.set()
    msg = Float64MultiArray(data=[1.0] * 8)
    t = time.monotonic()
    end = t + seconds
    while t < end:
        pub.publish(msg)
        sent.value += 1
        t += 1.0 / rate
        wait = t - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    node.destroy_node()
    rclpy.shutdown()


def run(kind, seconds, rate, cost, domain_id):
    """Overload one subscriber for ``seconds``; return its RSS samples."""
    import rclpy
    from ff_snap_ros.nodes.common import make_executor
    from std_msgs.msg import Float64MultiArray
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('overload_subscriber', context=ctx)
    served = [0]

    def callback(msg):
        served[0] += 1
        end = time.perf_counter() + cost
        while time.perf_counter() < end:
            pass
    node.create_subscription(Float64MultiArray, 'overload', callback, 10)
    executor = make_executor(kind, ctx)
    executor.add_node(node)
    spawn = multiprocessing.get_context('spawn')
    start = spawn.Event()
    sent = spawn.Value('q', 0, lock=False)
    pub = spawn.Process(target=_publish,
                        args=(domain_id, seconds, rate, start, sent))
    pub.start()
    while not start.is_set():
        if not pub.is_alive():
            raise RuntimeError('the publisher process ended before it '
                               'started (exit %s)' % pub.exitcode)
        executor.spin_once(timeout_sec=0.01)
    t0 = time.monotonic()
    rss0 = rss_mb()
    samples = []
    while time.monotonic() - t0 < seconds:
        executor.spin_once(timeout_sec=0.01)
        t = time.monotonic() - t0
        if not samples or t - samples[-1][0] >= 1.0:
            samples.append((round(t, 2), round(rss_mb(), 1), served[0]))
    pub.join(seconds + 30.0)
    if pub.is_alive():
        pub.terminate()
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    # Growth over the second half: past the start-up allocations.
    half = [s for s in samples if s[0] >= seconds / 2]
    growth = (half[-1][1] - half[0][1]) / max(1e-9, half[-1][0] - half[0][0])
    return dict(executor=kind, rss_start_mb=rss0, rss_end_mb=samples[-1][1],
                growth_mb_per_s=growth,
                served_per_s=samples[-1][2] / samples[-1][0],
                sent_per_s=sent.value / seconds, samples=samples)


def main(argv=None):
    """Run both executors; print a line each or JSON."""
    p = argparse.ArgumentParser(prog='bench_overload_memory')
    p.add_argument('--seconds', type=float, default=20.0)
    p.add_argument('--rate', type=float, default=2000.0)
    p.add_argument('--cost', type=float, default=0.002)
    p.add_argument('--domain-id', type=int, default=95)
    p.add_argument('--executor', choices=('events', 'single'),
                   help='run only this one, in this process (default: '
                   'each in a fresh process of its own)')
    json_option(p, 'overload-memory')
    args = p.parse_args(argv)
    if args.executor:
        results = [run(args.executor, args.seconds, args.rate, args.cost,
                       args.domain_id)]
    else:
        # A fresh process each: no heap left over from the other run.
        results = []
        for kind in ('events', 'single'):
            out = subprocess.run(
                [sys.executable, __file__, '--executor', kind, '--json', '-',
                 '--seconds', str(args.seconds), '--rate', str(args.rate),
                 '--cost', str(args.cost), '--domain-id',
                 str(args.domain_id)],
                check=True, capture_output=True, text=True).stdout
            results += json.loads(out)['results']
    report(args.json, {'machine': machine(), 'seconds': args.seconds,
                       'rate': args.rate, 'cost_s': args.cost,
                       'results': results}, text)
    return 0


def text(res):
    """Print a line per executor of :func:`main`'s result."""
    print(res['machine'])
    for r in res['results']:
        print('%-6s executor: sent %5.0f/s, served %5.0f/s, RSS %.1f -> '
              '%.1f MB, growth %.3f MB/s' % (
                  r['executor'], r['sent_per_s'], r['served_per_s'],
                  r['rss_start_mb'], r['rss_end_mb'], r['growth_mb_per_s']))


if __name__ == '__main__':
    raise SystemExit(main())
