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
The lockstep ROS loop: speed, per-node compute, latency, where time goes.

Needs the colcon install (``make bench`` sources it).  In one process the
callbacks are timed by wrapping them; as processes, the speed and the
plant's y -> u round trip (from its log) are measured.
"""

import collections
import os
import re
import shutil
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import machine  # noqa: E402
from ff_snap_ros import bringup  # noqa: E402
from ff_snap_ros.core import experiment  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.publisher import Publisher  # noqa: E402

SPENT = collections.defaultdict(float)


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
        SPENT['  (publish %s)' % self.topic_name] += time.perf_counter() - t0
    Publisher.publish = timed_publish


def run(setup, processes, domain_id, executor='events'):
    out = tempfile.mkdtemp()
    cfgs = bringup.node_configs(setup, 'mr', output_dir=out)
    for c in cfgs:          # write the run after the timed part, not in it
        if c.exe == 'logger_node':
            c.params['samples'] = 0
    with bringup.Bringup(cfgs, processes=processes, domain_id=domain_id,
                         executor=executor) as b:
        b.wait_for_graph(60)
        b.reset()
        SPENT.clear()
        wall = b.run(setup.samples)
        b.spin_until(lambda: False, 0.5)      # the last messages
        b.call('/logger_node/save', timeout=60)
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
    return setup.samples * setup.ts / wall, wall / setup.samples * 1e6, lat


def main():
    """Print the loop benchmark (markdown)."""
    setup = experiment.paper_setup(move=dict(repeat=5))
    print('Lockstep closed loop (5 nodes, mr, %d samples = %.2f s '
          'simulated)  \n%s\n' % (setup.samples, setup.samples * setup.ts,
                                  machine()))
    print('| configuration | sim s / wall s | wall per sample [us] | '
          'median y -> u round trip [us] |')
    print('|---|---|---|---|')
    rows = [('one process, EventsExecutor', False, 'events'),
            ('one process, SingleThreadedExecutor', False, 'single'),
            ('one process per node (EventsExecutor)', True, 'events')]
    spent = None
    for i, (name, proc, ex) in enumerate(rows):
        if not proc and spent is None:
            instrument()
        speed, per, lat = run(setup, proc, 150 + i, ex)
        if not proc and ex == 'events':
            spent = dict(SPENT)
            per_events = per
        print('| %s | %.2f | %.0f | %.0f |' % (name, speed, per, lat))
    print('\nWhere the time goes, one process, EventsExecutor, per sample '
          '(callbacks include the publishes they make):\n')
    print('| callback or publish | us per sample |')
    print('|---|---|')
    total = 0.0
    for key, v in sorted(spent.items(), key=lambda kv: -kv[1]):
        us = v / setup.samples * 1e6
        if not key.startswith('  '):
            total += us
        print('| %s | %.1f |' % (key.strip(), us))
    print('| **all callbacks** | %.0f of %.0f |' % (total, per_events))
    print('| **executor, DDS, message conversion** | %.0f |'
          % (per_events - total))


if __name__ == '__main__':
    main()
