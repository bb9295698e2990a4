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
The lockstep ROS loop against the offline loop: speed, where time goes.

Needs the colcon install (``make bench`` sources it).  One run measures,
side by side on the same machine and move: the offline loop
(``core.loop.run_method``) and the ROS loop in one process and as one
process per node, each with the compact fine-grid layout (the default:
``Float64MultiArray``, ``fine_batch`` periods a message) and with the
self-describing one (``JointTrajectory``, one period a message, the layout
before 2026-12-15).  Speeds are simulated seconds per wall second
(``rt_factor``); the ratios to the offline loop are what to compare across
machines.  In one process the callbacks are timed by wrapping them.
The throughput targets are judged on ``--runs`` rounds (default 3) of
the offline loop, the loop in one process and as processes, run back to
back and not instrumented: the median of the rounds' ratios decides, and
each loop's best round is reported as its speed.
``--json [PATH]`` records the result (bench/results/loop.json; ``-``
prints the JSON instead of the markdown; ``--out PATH`` is ``--json PATH``).
"""

import argparse
import collections
import os
import re
import shutil
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, md_table, report  # noqa: E402
from ff_snap_ros import bringup  # noqa: E402
from ff_snap_ros.core import experiment, loop, paper  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.publisher import Publisher  # noqa: E402

SPENT = collections.defaultdict(float)
#: The layouts compared: name -> (fine_layout, fine_batch,
#: reference_batch); 'trajectory' is the loop before 2026-12-15.
LAYOUTS = {'compact': ('compact', paper.FINE_BATCH, paper.FINE_BATCH),
           'trajectory': ('trajectory', 1, 1)}
#: The throughput targets: ROS speed / offline speed.
TARGETS = {'in_process': 1 / 10, 'processes': 1 / 20}


def instrument():
    """Time every subscription callback and every publish (in-process)."""
    create = Node.create_subscription

    def create_subscription(self, msg_type, topic, callback, qos, **kw):
        key = '%s <- %s' % (self.get_name(), topic)

        def timed(msg):
            t0 = time.perf_counter()
            callback(msg)
            SPENT[key] += time.perf_counter() - t0
        return create(self, msg_type, topic, timed, qos, **kw)
    Node.create_subscription = create_subscription
    publish = Publisher.publish

    def timed_publish(self, msg):
        t0 = time.perf_counter()
        publish(self, msg)
        SPENT['(publish %s)' % self.topic_name] += time.perf_counter() - t0
    Publisher.publish = timed_publish


def offline(setup, method='mr', repeat=3):
    """Return the offline loop's speed [simulated s / wall s], best of 3."""
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        loop.run_method(setup, method)
        best = min(best, time.perf_counter() - t0)
    return setup.samples * setup.ts / best


def run(setup, processes, domain_id, layout='compact', executor='events',
        method='mr', progress=None, logger=True):
    """
    Run the lockstep ROS loop once; return its figures (a dict).

    ``rt_factor`` (simulated s / wall s), ``us_per_sample`` and the median
    y -> u round trip of the plant [us].  ``progress(n, samples)`` is
    called about every 0.5 s of the run (``Bringup.run``).  ``logger``
    False: the loop without logger_node (what the logger costs).
    """
    out = tempfile.mkdtemp()
    fine_layout, fine_batch, reference_batch = LAYOUTS[layout]
    cfgs = bringup.node_configs(setup, method, output_dir=out,
                                fine_layout=fine_layout,
                                fine_batch=fine_batch,
                                reference_batch=reference_batch)
    if not logger:
        cfgs = [c for c in cfgs if c.exe != 'logger_node']
    for c in cfgs:          # write the run after the timed part, not in it
        if c.exe == 'logger_node':
            c.params['samples'] = 0
    with bringup.Bringup(cfgs, processes=processes, domain_id=domain_id,
                         executor=executor) as b:
        b.wait_for_graph(60)
        b.reset()
        SPENT.clear()
        wall = b.run(setup.samples, timeout=3600, progress=progress)
        spent = dict(SPENT)
        b.spin_until(lambda: False, 0.5)      # the last messages
        if logger:
            b.call('/logger_node/save', timeout=120)
        lat = None
        if not processes:
            lat = sorted(b.nodes['plant_simulator_node'].engine.latencies)
            lat = lat[len(lat) // 2] * 1e6
        workdir = b.workdir
    if processes:
        text = open(os.path.join(workdir, 'plant_simulator_node.log')).read()
        m = re.findall(r'round trip (\d+) us', text)
        lat = float(m[-1]) if m else float('nan')
    shutil.rmtree(out, ignore_errors=True)
    res = dict(rt_factor=setup.samples * setup.ts / wall,
               us_per_sample=wall / setup.samples * 1e6, round_trip_us=lat)
    if spent:
        res['breakdown_us_per_sample'] = {
            k: v / setup.samples * 1e6
            for k, v in sorted(spent.items(), key=lambda kv: -kv[1])}
    return res


def floor(domain, samples=2000, raw=False):
    """
    Measure the rclpy floor: two nodes in one process ping-pong a message.

    Per sample one message each way and nothing else (no numerics, no
    checks): what one delivery costs here [us per message], the price of
    every message the loop sends per sample.  ``raw``: as the loop sends
    its per-sample messages, bytes both ways (raw subscriptions, the
    bytes of ``layouts.wire_joint_values``), no message object.
    """
    import rclpy
    from ff_snap_ros.wire import layouts as itf
    from ff_snap_ros.nodes.common import DATA_QOS, make_executor, spin_until
    from sensor_msgs.msg import JointState
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        a = Node('floor_a', context=ctx)
        b = Node('floor_b', context=ctx)
        pub_a = a.create_publisher(JointState, 'ping', DATA_QOS)
        pub_b = b.create_publisher(JointState, 'pong', DATA_QOS)
        count = [0]

        pack = itf.wire_joint_values if raw else itf.pack_joint_values

        def on_ping(msg):
            pub_b.publish(msg)

        def on_pong(msg):
            count[0] += 1
            if count[0] < samples:
                pub_a.publish(pack(['joint1'], count[0], 5_000_000, [0.0]))
        b.create_subscription(JointState, 'ping', on_ping, DATA_QOS, raw=raw)
        a.create_subscription(JointState, 'pong', on_pong, DATA_QOS, raw=raw)
        ex = make_executor('events', context=ctx)
        ex.add_node(a)
        ex.add_node(b)
        spin_until(ex, lambda: pub_a.get_subscription_count() and
                   pub_b.get_subscription_count(), 30)
        spin_until(ex, lambda: False, 0.5)
        t0 = time.perf_counter()
        pub_a.publish(pack(['joint1'], 0, 5_000_000, [0.0]))
        spin_until(ex, lambda: count[0] >= samples, 120)
        wall = time.perf_counter() - t0
        ex.shutdown()
        a.destroy_node()
        b.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    return wall / (2 * count[0]) * 1e6


def ilc_trial(domain, layout, trials=3):
    """Median wall time of one ILC trial of the paper move over ROS [s]."""
    from ff_snap_ros.apps import tuner
    setup = experiment.paper_setup()
    theta = setup.theta()
    fine_layout, fine_batch, reference_batch = LAYOUTS[layout]
    times = []
    with tempfile.TemporaryDirectory() as out:
        with tuner.RosTrials(setup, 'mr', out=out, domain_id=domain,
                             fine_layout=fine_layout, fine_batch=fine_batch,
                             reference_batch=reference_batch) as ros:
            for _ in range(trials):
                t0 = time.perf_counter()
                ros.run(theta)
                times.append(time.perf_counter() - t0)
    return statistics.median(times)


def offline_trial(trials=3):
    """Median wall time of one offline ILC trial of the paper move [s]."""
    setup = experiment.paper_setup()
    theta = setup.theta()
    times = []
    for _ in range(trials):
        t0 = time.perf_counter()
        loop.run_method(setup, 'mr', theta=theta)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def rounds(setup, runs, domain):
    """
    Measure the targets' three loops one after the other, ``runs`` times.

    Each round measures the offline loop (best of 3), the ROS loop in one
    process and as processes, back to back, so that each round's ratios
    compare loops run within seconds of each other on a machine whose
    speed drifts (by up to 2x within minutes on the shared machine of
    2026-12-15).  Nothing is instrumented here.
    """
    out = []
    for i in range(runs):
        off = offline(setup)
        one = run(setup, False, domain + 2 * i)['rt_factor']
        many = run(setup, True, domain + 2 * i + 1)['rt_factor']
        out.append(dict(offline_rt_factor=off, in_process_rt_factor=one,
                        processes_rt_factor=many,
                        in_process_over_offline=one / off,
                        processes_over_offline=many / off))
    return out


def measure(setup, domain=150, runs=3):
    """Every configuration, side by side; return the JSON object."""
    res = dict(machine=machine(), samples=setup.samples,
               simulated_s=setup.samples * setup.ts, method='mr',
               floor_us_per_message=floor(domain + 20),
               floor_raw_us_per_message=floor(domain + 21, raw=True),
               layouts={})
    res['rounds'] = rounds(setup, runs, domain + 30)
    res['offline_rt_factor'] = max(r['offline_rt_factor']
                                   for r in res['rounds'])
    instrument()
    for i, layout in enumerate(LAYOUTS):
        res['layouts'][layout] = dict(
            fine_layout=LAYOUTS[layout][0], fine_batch=LAYOUTS[layout][1],
            reference_batch=LAYOUTS[layout][2],
            in_process=run(setup, False, domain + 3 * i, layout),
            in_process_single=run(setup, False, domain + 3 * i + 1, layout,
                                  'single'),
            processes=run(setup, True, domain + 3 * i + 2, layout))
    # What the logger (its callbacks and its bag) costs the loop.
    res['without_logger'] = dict(
        in_process=run(setup, False, domain + 6, logger=False),
        processes=run(setup, True, domain + 7, logger=False))
    res['ilc_trial_s'] = dict(
        offline=offline_trial(),
        **{'ros_in_process_%s' % layout: ilc_trial(domain + 10 + i, layout)
           for i, layout in enumerate(LAYOUTS)})
    new = res['layouts']['compact']
    res['breakdown_us_per_sample'] = new['in_process'][
        'breakdown_us_per_sample']
    # The targets: each loop's best round, and the median of the rounds'
    # own ratios (paired in time), which decides.
    for key, target in TARGETS.items():
        speeds = [r['%s_rt_factor' % key] for r in res['rounds']]
        ratios = [r['%s_over_offline' % key] for r in res['rounds']]
        res['%s_rt_factor' % key] = max(speeds)
        res['%s_over_offline' % key] = statistics.median(ratios)
        res['%s_over_offline_range' % key] = [min(ratios), max(ratios)]
        res['%s_target' % key] = target
        res['%s_target_met' % key] = res['%s_over_offline' % key] >= target
    return res


def markdown(res):
    """Print the results as markdown."""
    print('Lockstep closed loop (5 nodes, %s, %d samples = %.2f s simulated)'
          '  \n%s\n' % (res['method'], res['samples'], res['simulated_s'],
                        res['machine']))
    off = res['offline_rt_factor']
    rows = [['offline loop (core.loop.run_method)', '%.1f' % off, '', '',
             '1']]
    for layout, r in res['layouts'].items():
        for key, label in (('in_process', 'one process, EventsExecutor'),
                           ('in_process_single',
                            'one process, SingleThreadedExecutor'),
                           ('processes', 'one process per node')):
            x = r[key]
            name = '%s, %s (batches %d, %d)' % (
                label, layout, r['fine_batch'], r.get('reference_batch', 1))
            rows.append([name,
                         '%.2f' % x['rt_factor'],
                         '%.0f' % x['us_per_sample'],
                         '%.0f' % x['round_trip_us'],
                         '1/%.1f' % (off / x['rt_factor'])])
    for key, label in (('in_process', 'one process, EventsExecutor'),
                       ('processes', 'one process per node')):
        x = res['without_logger'][key]
        rows.append(['%s, compact, **without logger_node**' % label,
                     '%.2f' % x['rt_factor'], '%.0f' % x['us_per_sample'],
                     '%.0f' % x['round_trip_us'],
                     '1/%.1f' % (off / x['rt_factor'])])
    print(md_table(['configuration', 'sim s / wall s', 'wall per sample '
                    '[us]', 'median y -> u round trip [us]',
                    'speed / offline'], rows))
    print('\n(One run each, the in-process ones with every callback timed;'
          ' the targets are judged on the rounds below.)\n')
    rows = [[str(i + 1), '%.1f' % r['offline_rt_factor'],
             '%.2f' % r['in_process_rt_factor'],
             '1/%.1f' % (1 / r['in_process_over_offline']),
             '%.2f' % r['processes_rt_factor'],
             '1/%.1f' % (1 / r['processes_over_offline'])]
            for i, r in enumerate(res['rounds'])]
    print(md_table(['round', 'offline', 'one process', '/ offline',
                    'processes', '/ offline'], rows))
    lo, hi = res['in_process_over_offline_range']
    plo, phi = res['processes_over_offline_range']
    print('\nTargets, the median of the rounds\' ratios: in one '
          'process >= 1/10 of offline: %s (1/%.1f; rounds 1/%.1f-1/%.1f); '
          'as processes >= 1/20: %s (1/%.1f; rounds 1/%.1f-1/%.1f).'
          % ('met' if res['in_process_target_met'] else 'NOT met',
             1 / res['in_process_over_offline'], 1 / hi, 1 / lo,
             'met' if res['processes_target_met'] else 'NOT met',
             1 / res['processes_over_offline'], 1 / phi, 1 / plo))
    print('\nThe rclpy floor here: one JointState delivered between two nodes'
          ' in one process costs %.0f us as a message, %.0f us as bytes '
          '(raw subscriptions, as the loop sends its per-sample messages; '
          'publish, DDS, take, callback; a bare ping-pong).  Per sample the '
          'loop delivers y[k] 4 times, u_ff[k] twice, u[k] and its stamped '
          'twin once each, and half a batched message (reference, fine '
          'grids): 8.5 deliveries, %.0f us at the bytes price.'
          % (res['floor_us_per_message'], res['floor_raw_us_per_message'],
             8.5 * res['floor_raw_us_per_message']))
    t = res['ilc_trial_s']
    print('\nOne ILC trial of the paper move (%d samples; the run, its bag,'
          ' NPZ and summary): offline %.2f s; over ROS in one process %s.'
          % (experiment.paper_setup().samples, t['offline'], ', '.join(
              '%s layout %.2f s' % (k.rsplit('_', 1)[-1], v)
              for k, v in t.items() if k != 'offline')))
    for layout, r in res['layouts'].items():
        spent = r['in_process']['breakdown_us_per_sample']
        per = r['in_process']['us_per_sample']
        print('\nWhere the time goes, one process, EventsExecutor, %s, per '
              'sample (callbacks include the publishes they make):\n'
              % layout)
        total = sum(v for k, v in spent.items() if not k.startswith('('))
        rows = [[k, '%.1f' % v] for k, v in spent.items()]
        rows += [['**all callbacks**', '%.0f of %.0f' % (total, per)],
                 ['**executor, DDS, message conversion**',
                  '%.0f' % (per - total)]]
        print(md_table(['callback or publish', 'us per sample'], rows))


def main(argv=None):
    """Measure; print markdown; --json records the result."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    json_option(p, 'loop')
    p.add_argument('--out', metavar='PATH', help='the same as --json PATH')
    p.add_argument('--repeat', type=int, default=5,
                   help='repeats of the paper move (default 5)')
    p.add_argument('--runs', type=int, default=3, choices=range(1, 21),
                   metavar='1..20',
                   help='rounds of the targets\' loops (default 3)')
    args = p.parse_args(argv)
    setup = experiment.paper_setup(move=dict(repeat=args.repeat))
    res = measure(setup, runs=args.runs)
    report(args.out or args.json, res, markdown)


if __name__ == '__main__':
    main()
