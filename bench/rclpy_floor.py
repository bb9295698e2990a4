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
The rclpy floor: two processes that exchange only y[k] and u[k].

What no loop of rclpy processes can go below on this machine: a "plant"
process publishes y[k] (``sensor_msgs/JointState``, the bytes the plant
sends) on a timer at Ts and takes u[k] (``std_msgs/Float64MultiArray``);
a "controller" process answers each y[k] with u[k].  Both use the
EventsExecutor, the loop's QoS and its SCHED_FIFO priorities (plant 80,
feedback 75; refused without the right, then the normal scheduler).
:func:`measure` returns their CPU over the run and the reply time.
"""

import multiprocessing
import os
import time

import numpy as np


def _proc_cpu_s(pid):
    with open('/proc/%d/stat' % pid) as f:
        parts = f.read().rsplit(')', 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf('SC_CLK_TCK')


def _side(role, ts, joints, seconds, domain_id, out):
    """Run one side for ``seconds`` (+ start-up); put reply times in out."""
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(
            80 if role == 'plant' else 75))
    except OSError:
        pass
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from ff_snap_ros.nodes.common import DATA_QOS, INPUT_QOS, make_executor
    from ff_snap_ros.wire import layouts as itf
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node('floor_' + role, context=ctx)
    names = ['joint%d' % (j + 1) for j in range(joints)]
    ts_ns = int(round(ts * 1e9))
    sent, replies = {}, []
    if role == 'plant':
        pub = node.create_publisher(JointState, 'joint_states', INPUT_QOS)

        def tick():
            k = time.monotonic_ns() // ts_ns
            sent[k] = time.perf_counter()
            pub.publish(itf.wire_joint_values(names, k, ts_ns,
                                              np.zeros(joints), epoch='f'))

        def on_u(data):
            if sent:
                replies.append(time.perf_counter() - sent[max(sent)])
                sent.clear()
        node.create_subscription(Float64MultiArray, 'effort_command', on_u,
                                 DATA_QOS, raw=True)
        node.create_timer(ts, tick)
    else:
        pub = node.create_publisher(Float64MultiArray, 'effort_command',
                                    DATA_QOS)
        u = np.zeros(joints)
        node.create_subscription(
            JointState, 'joint_states',
            lambda data: pub.publish(itf.wire_command(u)), INPUT_QOS,
            raw=True)
    ex = make_executor('events', ctx)
    ex.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    out.put((role, replies))
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def measure(ts, seconds, domain_id, joints=1, warmup=5.0):
    """
    Run the two processes; return their CPU and the reply time.

    ``floor_cpu_percent``: both processes' CPU over ``seconds`` after
    ``warmup`` (discovery), in % of one core; ``floor_reply_p50_ms``,
    ``floor_reply_p99_ms``: from y[k] sent to u[k] received.
    """
    mp = multiprocessing.get_context('spawn')
    out = mp.Queue()
    procs = [mp.Process(target=_side, args=(role, ts, joints,
                                            seconds + warmup + 2.0,
                                            domain_id, out))
             for role in ('controller', 'plant')]
    for p in procs:
        p.start()
    time.sleep(warmup)
    c0, t0 = sum(_proc_cpu_s(p.pid) for p in procs), time.monotonic()
    time.sleep(seconds)
    c1, t1 = sum(_proc_cpu_s(p.pid) for p in procs), time.monotonic()
    got = dict(out.get(timeout=60) for _ in procs)
    for p in procs:
        p.join(30)
    replies = np.array(got['plant'][int(warmup / ts):]) * 1e3
    return {'floor_cpu_percent': 100.0 * (c1 - c0) / (t1 - t0),
            'floor_reply_p50_ms': float(np.percentile(replies, 50))
            if replies.size else None,
            'floor_reply_p99_ms': float(np.percentile(replies, 99))
            if replies.size else None,
            'floor_samples': int(replies.size)}


if __name__ == '__main__':
    import json
    import sys
    ts = float(sys.argv[1]) if len(sys.argv) > 1 else 5e-3
    print(json.dumps(measure(ts, 20.0, 91), indent=1))
