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
Run recorder: RunningSummary + BackgroundWriter into a bag, per period.

Feeds ``--hours`` (default 1) of synthetic 200 Hz periods, N = 20 fine
points per joint, for J = 1 and 6, through what the logger does per
period: serialize and enqueue the loop's seven messages (reference_fine,
output_fine, error_fine, joint_states, feedforward_stamped,
effort_command_stamped, effort_command) and update a RunningSummary.
The messages come from a pool of 2000 distinct periods (10 s of smooth
motion plus noise; chunks are compressed one by one, so the cycle does
not flatter the bag size), restamped per period, as a subscriber would
hand them over; building them with the Python setters is not counted.
By default they are CDR bytes, as a ``raw=True`` subscription delivers
them; ``--messages`` submits message objects, serialized by rclpy in
``submit`` (what a typed subscription costs on top).  The
bag goes to a temporary folder.  Reports wall µs per period (all work,
both threads), the caller's share (enqueue + summary), bag MB per hour
and the RSS growth in MB per hour (least-squares slope of VmRSS read
from /proc/self/status at intervals, after the first 5 %).  The producer
backs off when the queue is long so that nothing is dropped: the
figures are throughput, not a 200 Hz pacing test.  ``--json [PATH]``
records them (bench/results/recorder.json; ``-`` prints the JSON instead).
"""

import argparse
import os
import struct
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, report, rss_mb  # noqa: E402
from ff_snap_ros.core import metrics  # noqa: E402
from ff_snap_ros.recording.bag import (BagWriter,  # noqa: E402
                                       loop_custom_data, LOOP_TOPICS)
from ff_snap_ros.recording.writers import BackgroundWriter  # noqa: E402
from ff_snap_ros.wire import layouts as itf  # noqa: E402
from rclpy.serialization import (deserialize_message,  # noqa: E402
                                 serialize_message)
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

TS_NS = 5_000_000
N = 20
H_NS = TS_NS // N
RATE = 200
BLOCK = 2000               # periods of synthetic data made at once


def synthetic(j, k0, rng):
    """Make a block of smooth-plus-noise periods (r, r', r''; y; per k)."""
    t = (k0 + np.arange(BLOCK * N) / N) * (TS_NS / 1e9)
    w = 2 * np.pi * 0.5 * (1 + np.arange(j))[None, :]
    r = np.sin(w * t[:, None])
    v = w * np.cos(w * t[:, None])
    a = -w * w * r
    y = r + 1e-4 * rng.standard_normal(r.shape)
    shape = (BLOCK, N, j)
    return (np.stack([r.reshape(shape), v.reshape(shape),
                      a.reshape(shape)], axis=-1),
            y.reshape(shape), rng.standard_normal((BLOCK, 3, j)))


def message_pool(j, rng, raw):
    """Make BLOCK periods of the loop's seven messages, as received."""
    joints = ['joint%d' % (i + 1) for i in range(j)]
    ref, out, per_k = synthetic(j, 0, rng)
    ref_p = itf.FinePacker(joints, TS_NS, H_NS)
    pool = []
    for i in range(BLOCK):
        e = ref[i, :, :, 0] - out[i]                         # (N, J)
        msgs = [('/reference_fine', ref_p.pack(i, ref[i])),
                ('/output_fine', itf.pack_fine(joints, i, TS_NS, H_NS,
                                               out[i])),
                ('/error_fine', itf.pack_fine(joints, i, TS_NS, H_NS, e))]
        # FinePacker reuses its message: keep a copy.
        msgs[0] = (msgs[0][0], deserialize_message(
            serialize_message(msgs[0][1]), JointTrajectory))
        for name, field, row in (('joint_states', 'position', 0),
                                 ('feedforward_stamped', 'effort', 1),
                                 ('effort_command_stamped', 'effort', 2)):
            msgs.append(('/' + name, itf.pack_joint_values(
                joints, i, TS_NS, per_k[i, row], field)))
        msgs.append(('/effort_command', itf.pack_command(per_k[i, 2])))
        if raw:
            msgs = [(t, serialize_message(m), hasattr(m, 'header'))
                    for t, m in msgs]
        pool.append((msgs, e.T.copy(), ref[i, :, :, 1].T.copy(),
                     ref[i, :, :, 2].T.copy()))
    return joints, pool


def run(j, hours, folder, raw):
    """Benchmark one joint count; a dict of the figures."""
    periods = int(round(hours * 3600 * RATE))
    joints, pool = message_pool(j, np.random.default_rng(0), raw)
    bag = BagWriter(os.path.join(folder, 'bench_j%d' % j),
                    custom_data=loop_custom_data(joints, TS_NS, N))
    for name, typ in LOOP_TOPICS.items():
        bag.add_topic('/' + name, typ)
    writer = BackgroundWriter(bag)
    summary = metrics.RunningSummary(N)
    samples = []
    caller = 0.0
    t0 = time.perf_counter()
    for k in range(periods):
        msgs, e, v, a = pool[k % BLOCK]
        stamp = k * TS_NS
        c0 = time.perf_counter()
        sec, nsec = divmod(stamp, 1_000_000_000)
        if raw:
            # As from a raw subscription: CDR bytes, restamped in place
            # (the std_msgs/Header stamp follows the 4-byte CDR header).
            for topic, data, stamped in msgs:
                if stamped:
                    data = bytearray(data)
                    struct.pack_into('<iI', data, 4, sec, nsec)
                    data = bytes(data)
                writer.submit(topic, data, stamp)
        else:
            for topic, msg in msgs:
                if hasattr(msg, 'header'):
                    msg.header.stamp.sec = sec
                    msg.header.stamp.nanosec = nsec
                writer.submit(topic, msg, stamp)  # serializes: O(message)
        summary.update(e, velocity=v, acceleration=a)
        caller += time.perf_counter() - c0
        if k % 1000 == 0:
            samples.append((k / (RATE * 3600.0), rss_mb()))
            while writer.stats()['queued'] > 1400:  # 1 s of messages
                time.sleep(0.005)            # back off: never drop
    writer.close()
    wall = time.perf_counter() - t0
    st = writer.stats()
    summary.result()
    h = np.array([s[0] for s in samples])
    m = np.array([s[1] for s in samples])
    keep = h >= 0.05 * h[-1]
    slope = float(np.polyfit(h[keep], m[keep], 1)[0]) if keep.sum() > 2 \
        else float('nan')
    size = os.path.getsize(os.path.join(bag.path, bag.file_name))
    per_hour = periods / (RATE * 3600.0)
    return {'joints': j, 'input': 'bytes' if raw else 'messages',
            'periods': periods, 'hours': per_hour,
            'us_per_period': 1e6 * wall / periods,
            'caller_us_per_period': 1e6 * caller / periods,
            'bag_mb_per_hour': size / 1e6 / per_hour,
            'rss_mb_per_hour': slope, 'rss_mb_start': float(m[0]),
            'rss_mb_end': float(m[-1]),
            'messages': st['written'], 'dropped': st['dropped'],
            'chunks': bag.chunks}


def main(argv=None):
    """Print the recorder figures (markdown); --json records them."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    p.add_argument('--hours', type=float, default=1.0)
    p.add_argument('--joints', type=int, nargs='+', default=[1, 6])
    p.add_argument('--messages', action='store_true', help='submit message '
                   'objects (serialized in submit) instead of CDR bytes')
    json_option(p, 'recorder')
    args = p.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory(prefix='bench_recorder-') as tmp:
        for j in args.joints:
            results.append(run(j, args.hours, tmp, not args.messages))
    report(args.json, {'machine': machine(), 'hours': args.hours,
                       'input': 'messages' if args.messages else 'CDR bytes',
                       'results': results}, text)


def text(res):
    """Print the table of :func:`main`'s result (markdown)."""
    print('Run recorder, %.2f h of 200 Hz periods, N = %d, input %s  \n'
          '%s\n' % (res['hours'], N, res['input'], res['machine']))
    print('| J | µs / period (all) | µs / period (caller) | bag MB / h | '
          'RSS growth MB / h | dropped |')
    print('|---|---|---|---|---|---|')
    for r in res['results']:
        print('| %d | %.0f | %.0f | %.0f | %.2f | %d |' % (
            r['joints'], r['us_per_period'], r['caller_us_per_period'],
            r['bag_mb_per_hour'], r['rss_mb_per_hour'], r['dropped']))


if __name__ == '__main__':
    main()
