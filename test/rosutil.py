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

"""Helpers of the ROS tests: a probe node, spinning, parameters."""

import subprocess
import time

from ff_snap_ros.nodes.common import DATA_QOS, spin_until
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message


class Probe(Node):
    """A test node: records what arrives, publishes what the test says."""

    def __init__(self, context, name='probe', cli_args=None):
        super().__init__(name, context=context, cli_args=cli_args)
        self.got = {}
        self.pubs = {}

    def listen(self, msg_type, topic, qos=DATA_QOS):
        """Record every message on ``topic`` in ``self.got[topic]``."""
        self.got[topic] = []
        self.create_subscription(msg_type, topic,
                                 self.got[topic].append, qos)
        return self.got[topic]

    def publisher(self, msg_type, topic):
        """Return (and keep) a publisher on ``topic``."""
        self.pubs[topic] = self.create_publisher(msg_type, topic, DATA_QOS)
        return self.pubs[topic]

    def matched(self, topic, publishers=0, subscribers=0):
        """Return True when ``topic`` has at least these endpoints."""
        return (self.count_publishers(topic) >= publishers
                and self.count_subscribers(topic) >= subscribers)


def spin(executor, cond, timeout=10.0):
    """Spin until ``cond()``; fail the test if it does not happen."""
    assert spin_until(executor, cond, timeout), 'timed out after %.1f s' % (
        timeout,)


def spin_for(executor, seconds):
    """Spin for a while (to let messages that should not come, not come)."""
    spin_until(executor, lambda: False, seconds)


def set_params(node, **values):
    """Set parameters on an in-process node; return the results."""
    return node.set_parameters([Parameter(k, value=v)
                                for k, v in values.items()])


def deliver(node, topic, msg):
    """
    Hand ``msg`` to ``node``'s subscription of ``topic``, as DDS would.

    What the subscription's callback gets from rclpy: the message's CDR
    bytes for a raw subscription, else the message.
    """
    sub = next(s for s in node.subscriptions
               if s.topic_name.rsplit('/', 1)[-1] == topic)
    sub.callback(serialize_message(msg) if sub.raw else msg)


def stop_process(proc, timeout=15.0, sig=subprocess.signal.SIGINT):
    """Signal a node process (SIGINT: like Ctrl-C); return its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
    end = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < end:
        time.sleep(0.05)
    if proc.poll() is None:
        proc.kill()
    return proc.wait()


def node_exit(exe, params, sub_env, tmp_path):
    """Run node ``exe`` from a params file to its end; return the process."""
    from ff_snap_ros import bringup
    pfile = bringup.write_params_file(tmp_path / 'p.yaml', exe, params)
    return subprocess.run([bringup.executable(exe),
                           '--ros-args', '--params-file', str(pfile)],
                          env=sub_env, capture_output=True, text=True,
                          timeout=60)


def plant_exit(params, sub_env, tmp_path):
    """Run plant_simulator_node from a params file; return the process."""
    return node_exit('plant_simulator_node', params, sub_env, tmp_path)
