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
The logger's bag is on the experiment's timeline: each message at k Ts.

A lockstep run is faster than real time, so wall-clock receive times
squeeze its 0.93 s into a tenth of that.  Read back with the ``mcap``
library alone (not the package's reader) and rclpy's deserializer, every
loop message's log time is its sample time, as ``ros2 bag record
--use-sim-time`` would log it, and the bag spans the run.
"""

import importlib
import os

from ff_snap_ros.apps import demo
from ff_snap_ros.core import experiment
from mcap.reader import make_reader
import numpy as np
import pytest
from rclpy.serialization import deserialize_message

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def get_message(type_name):
    """Return the class of ``pkg/msg/Type``."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(pkg + '.msg'), name)


def read_raw(path):
    """Return ``[(topic, type, log_time, publish_time, message)]``."""
    out = []
    with open(path, 'rb') as f:
        reader = make_reader(f)
        for schema, channel, msg in reader.iter_messages(
                log_time_order=False):
            cls = get_message(schema.name)
            out.append((channel.topic, schema.name, msg.log_time,
                        msg.publish_time, deserialize_message(msg.data, cls)))
        summary = reader.get_summary()
    return out, summary


def sample_ns(type_name, msg, ts_ns):
    """Return the sample time of a loop message: its stamp, or k0 Ts."""
    if type_name == 'std_msgs/msg/Float64MultiArray':
        return int(msg.data[0]) * ts_ns
    return msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec


def test_a_lockstep_bag_is_on_the_simulated_clock(domain_id, tmp_path):
    setup = experiment.paper_setup()
    ts_ns = int(round(setup.ts * 1e9))
    demo.compare(setup, ('mr',), out=str(tmp_path), domain_id=domain_id,
                 progress=False)
    msgs, summary = read_raw(os.path.join(tmp_path, 'mr', 'mr_0.mcap'))
    topics = {t for t, *_ in msgs}
    assert {'/joint_states', '/reference_fine', '/output_fine',
            '/feedforward_block', '/effort_command_block',
            '/error_fine'} <= topics
    for topic, type_name, log_time, _, msg in msgs:
        assert log_time == sample_ns(type_name, msg, ts_ns), topic
    y = sorted(t for topic, _, t, _, _ in msgs if topic == '/joint_states')
    # One measurement per sample, at k Ts of the simulated clock (from 0).
    assert len(y) == setup.samples
    np.testing.assert_array_equal(np.diff(y), ts_ns)
    assert y[0] < 10 * ts_ns
    stats = summary.statistics
    span = stats.message_end_time - stats.message_start_time
    run = setup.samples * ts_ns
    assert run <= span <= run + 20 * ts_ns, (span, run)
    # The publish time is when the logger took the message: wall clock.
    assert min(p for *_, p, _ in msgs) > 10 ** 18
