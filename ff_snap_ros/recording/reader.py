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
Reading bags: messages in file order, what a bag holds, crash recovery.

Reads stream chunk by chunk and stop cleanly at a truncated tail, so a
recording cut off by a crash is read up to its last complete chunk, and
:func:`recover` writes a complete bag from it.
"""

import os
import shutil
import tempfile

from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
import yaml

from ff_snap_ros.recording.bag import BagWriter, message_class

__all__ = ['read_bag_info', 'read_messages', 'recover']


def _mcap_path(path):
    path = os.fspath(path)
    if os.path.isdir(path):
        meta = os.path.join(path, 'metadata.yaml')
        if os.path.exists(meta):
            with open(meta, encoding='utf-8') as f:
                info = yaml.safe_load(f)['rosbag2_bagfile_information']
            return os.path.join(path, info['relative_file_paths'][0])
        files = sorted(f for f in os.listdir(path) if f.endswith('.mcap'))
        if not files:
            raise FileNotFoundError('no .mcap file in %s' % path)
        return os.path.join(path, files[0])
    return path


class _Scan:
    """Records of an MCAP file in order; stops cleanly at a truncation."""

    def __init__(self, path):
        self.path = _mcap_path(path)
        self.schemas = {}
        self.channels = {}
        self.metadata = []
        self.truncated = False
        self.error = None
        self.complete = False

    def __iter__(self):
        with open(self.path, 'rb') as f:
            records = StreamReader(f, emit_chunks=True).records
            while True:
                try:
                    rec = next(records)
                    if isinstance(rec, Chunk):
                        # The CRC check refuses a chunk cut short.
                        inner = breakup_chunk(rec, validate_crc=True)
                    else:
                        inner = [rec]
                except StopIteration:
                    self.complete = True
                    return
                except Exception as exc:   # a truncated or damaged tail
                    self.truncated, self.error = True, exc
                    return
                for r in inner:
                    if isinstance(r, Schema):
                        self.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        self.channels[r.id] = r
                    elif isinstance(r, Metadata):
                        self.metadata.append(r)
                    elif isinstance(r, Message):
                        yield r


def _decoder(schema, cache):
    """Message decoder of a schema: rclpy if the type is installed."""
    if schema.id in cache:
        return cache[schema.id]
    try:
        from rclpy.serialization import deserialize_message
        cls = message_class(schema.name)

        def dec(data, cls=cls):
            return deserialize_message(data, cls)
    except (ImportError, AttributeError, ValueError):
        from mcap_ros2.decoder import DecoderFactory
        dec = DecoderFactory().decoder_for('cdr', schema)
    cache[schema.id] = dec
    return dec


def read_messages(path, topics=None, raw=False, scan=None):
    """
    Yield ``(topic, message, log_time_ns)`` of a bag, in file order.

    Streams chunk by chunk (memory: one chunk) and reads a file without
    a summary -- a recording cut off by a crash -- up to its last
    complete chunk.  Messages are decoded with rclpy when their type is
    installed, otherwise by mcap-ros2-support from the bag's schema;
    ``raw=True`` yields the CDR bytes instead.

    Parameters
    ----------
    path : str
        Bag folder or ``.mcap`` file.
    topics : iterable of str, optional
        Only these topics.
    raw : bool
        Yield bytes, not decoded messages.
    scan : optional
        Internal: the scanner whose ``truncated`` flag the caller reads.

    """
    scan = scan if scan is not None else _Scan(path)
    wanted = None if topics is None else set(topics)
    cache = {}
    for m in scan:
        ch = scan.channels[m.channel_id]
        if wanted is not None and ch.topic not in wanted:
            continue
        if raw:
            yield ch.topic, m.data, m.log_time
        else:
            dec = _decoder(scan.schemas[ch.schema_id], cache)
            yield ch.topic, dec(m.data), m.log_time


def read_bag_info(path):
    """
    Describe what a bag holds, from its data (not ``metadata.yaml``).

    Returns a dict: ``topics`` (name -> type, message count, channel
    metadata), ``message_count``, ``start_ns``, ``end_ns``,
    ``custom_data``, ``truncated`` (the file has no complete end) and
    ``error`` (what stopped the read of a truncated file).
    """
    scan = _Scan(path)
    counts = {}
    start = end = None
    for m in scan:
        counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        start = m.log_time if start is None else min(start, m.log_time)
        end = m.log_time if end is None else max(end, m.log_time)
    custom = {}
    for md in scan.metadata:
        if md.name == 'rosbag2':
            body = yaml.safe_load(md.metadata.get('serialized_metadata',
                                                  '')) or {}
            custom = body.get('custom_data') or {}
    topics = {}
    for cid, ch in scan.channels.items():
        schema = scan.schemas[ch.schema_id]
        topics[ch.topic] = {'type': schema.name,
                            'count': counts.get(cid, 0),
                            'metadata': dict(ch.metadata),
                            'definition': schema.data.decode()}
    return {'topics': topics, 'message_count': sum(counts.values()),
            'start_ns': start, 'end_ns': end, 'custom_data': custom,
            'truncated': scan.truncated,
            'error': None if scan.error is None else repr(scan.error)}


def recover(path):
    """
    Make a complete bag of a recording cut off by a crash.

    Every complete chunk of ``<run>_0.mcap`` is copied into a new file
    with a summary, which replaces the old one; then ``metadata.yaml`` is
    written.  Returns the number of messages kept.
    """
    path = os.path.abspath(os.fspath(path))
    src = _mcap_path(path)
    info = read_bag_info(path)
    tmp = tempfile.mkdtemp(prefix='.recover-', dir=path)
    inner = os.path.join(tmp, os.path.basename(path))
    try:
        bag = BagWriter(inner, custom_data=info['custom_data'])
        for name, t in info['topics'].items():
            qos = t['metadata'].get('offered_qos_profiles') or ''
            bag.add_topic(name, t['type'],
                          qos=(yaml.safe_load(qos) or []) if qos else [],
                          definition=t['definition'])
        for topic, data, log_time in read_messages(path, raw=True):
            bag.write(topic, data, log_time)
        bag.close()
        os.replace(os.path.join(inner, bag.file_name), src)
        os.replace(os.path.join(inner, 'metadata.yaml'),
                   os.path.join(path, 'metadata.yaml'))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return bag.message_count
