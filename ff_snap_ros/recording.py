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
Streaming run recorder: rosbag2 bags (MCAP storage) written as a run goes.

A bag is a folder ``<run>/`` with ``<run>_0.mcap`` and ``metadata.yaml``,
the layout and formats of rosbag2 in ROS 2 Jazzy (metadata version 9), so
``ros2 bag info``, ``ros2 bag play`` and MCAP tools read it:

* MCAP profile ``ros2``; one schema per message type, named like
  ``sensor_msgs/msg/JointState``, encoding ``ros2msg``, holding the full
  concatenated ``.msg`` text as rosbag2 builds it (the type's own file,
  then each dependency after a line of 80 ``=`` and ``MSG: pkg/Type``);
  one channel per topic, message encoding ``cdr``, with the
  ``offered_qos_profiles`` (YAML, version 9 form) and ``topic_type_hash``
  metadata of rosbag2's MCAP plugin; a ``rosbag2`` metadata record with
  the serialized bag metadata, written at open (so that a truncated file
  still carries it) and again at close.
* Messages are serialized by rclpy (CDR, in C), cut to their exact
  length with zeroed padding (:func:`cdr_clean`), and written into chunks
  (zstd by default).  A chunk is closed when it holds ``chunk_bytes`` or
  spans ``chunk_span_ns`` of log time (1 s: at most 1 s of a 200 Hz
  loop), and on :meth:`BagWriter.flush`; memory is one chunk, whatever
  the run's length (plus ~0.1 kB of index per chunk for the summary).
* :meth:`BagWriter.close` writes the summary section (schemas, channels,
  statistics, chunk indexes), fsyncs, then writes ``metadata.yaml``
  atomically (message counts per topic, start, duration).  A crash loses
  at most the chunk in progress: every closed chunk stays readable from
  the truncated file by :func:`read_messages` (and :func:`recover` writes
  a complete bag from it).

:class:`BackgroundWriter` keeps all file I/O off the caller's thread: a
callback only serializes and enqueues (O(1)); a thread writes, flushes at
least every ``flush_period`` s and counts every message it had to drop.
:class:`ProcessWriter` does the same from a child process
(:class:`WriterProcess`, one per process, shared by its bags): the
caller's interpreter only queues bytes, and a killed caller's bags are
still closed by the child.

:func:`bag_to_npz` (console script ``bag_to_npz``) converts a recorded run
back into the NPZ schema of :mod:`ff_snap_ros.records`, in bounded memory.

Order of a run's files (:func:`close_run`): the bag is closed first
(summary, fsync, ``metadata.yaml``), then the JSON summary is written
atomically, so the JSON's presence means the bag is complete on disk.
"""

import argparse
import importlib
import json
import math
import os
import re
import shutil
import struct
import sys
import tempfile
import threading
import time
import zipfile
from collections import deque

from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, Writer
import numpy as np
import yaml

from ff_snap_ros.cdr import type_name

__all__ = [
    'BackgroundWriter', 'BagWriter', 'FINE_TOPICS', 'LOOP_TOPICS',
    'ProcessWriter', 'WriterProcess',
    'bag_to_npz', 'loop_topics',
    'cdr_clean', 'close_run', 'loop_custom_data', 'main', 'message_class',
    'message_definition', 'qos_to_dicts', 'read_bag_info',
    'read_messages', 'recover', 'type_hash', 'type_name',
]

#: rosbag2 metadata version of ROS 2 Jazzy.
METADATA_VERSION = 9
#: Separator of the definitions in a ``ros2msg`` schema (rosbag2's).
DEFINITION_SEPARATOR = '=' * 80 + '\n'

#: The loop's topics as the logger records them (relative names; pass the
#: resolved names to :meth:`BagWriter.add_topic`), for the
#: ``fine_layout`` 'trajectory'; :func:`loop_topics` gives them for either
#: layout.  ``error_fine`` is the logger's e(t) = r(t) - y(t) in the
#: fine-grid layout; the unstamped ``Float64MultiArray`` commands may be
#: recorded too, but the NPZ schema takes u and u_ff from their stamped
#: twins.
LOOP_TOPICS = {
    'reference_fine': 'trajectory_msgs/msg/JointTrajectory',
    'output_fine': 'trajectory_msgs/msg/JointTrajectory',
    'error_fine': 'trajectory_msgs/msg/JointTrajectory',
    'joint_states': 'sensor_msgs/msg/JointState',
    'feedforward_stamped': 'sensor_msgs/msg/JointState',
    'effort_command_stamped': 'sensor_msgs/msg/JointState',
    'feedforward': 'std_msgs/msg/Float64MultiArray',
    'effort_command': 'std_msgs/msg/Float64MultiArray',
}
#: The topics of the fine grid (their type is the ``fine_layout``'s).
FINE_TOPICS = ('reference_fine', 'output_fine', 'error_fine')


def loop_topics(layout):
    """Return :data:`LOOP_TOPICS` with the fine grids in ``layout``."""
    from ff_snap_ros import interfaces as itf
    name = itf.FINE_TYPE_NAMES[itf.fine_layout(layout)]
    return dict(LOOP_TOPICS, **{t: name for t in FINE_TOPICS})


_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
    'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
# rosbag2_cpp's LocalMessageDefinitionSource field-type pattern.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')


# -- message types and definitions --------------------------------------------

def message_class(name):
    """Return the installed Python class of a message type name."""
    pkg, _, cls = type_name(name).split('/')
    return getattr(importlib.import_module(pkg + '.msg'), cls)


def _share_dir(pkg):
    """``share/<pkg>`` from the ament index, else beside the Python code."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return get_package_share_directory(pkg)
    except (ImportError, LookupError, OSError, ValueError):
        pass
    # A pip (wheel) or merged install without AMENT_PREFIX_PATH: the
    # prefix holds lib/pythonX.Y/site-packages/<pkg> and share/<pkg>.
    mod = importlib.import_module(pkg)
    here = os.path.dirname(os.path.abspath(mod.__file__))
    for _ in range(6):
        here = os.path.dirname(here)
        cand = os.path.join(here, 'share', pkg)
        if os.path.isdir(os.path.join(cand, 'msg')):
            return cand
    raise LookupError('no share directory found for package %r' % pkg)


def _msg_text(name):
    pkg, _, cls = type_name(name).split('/')
    path = os.path.join(_share_dir(pkg), 'msg', cls + '.msg')
    with open(path, encoding='utf-8') as f:
        return f.read()


def _dependencies(text, pkg):
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if '/' in t else pkg + '/' + t)
    return sorted(deps)


def message_definition(msg_type):
    """
    Return the ``ros2msg`` schema text of a type, as rosbag2 writes it.

    The type's ``.msg`` file, then, depth first in sorted order, each
    dependency not yet included, preceded by a newline, 80 ``=`` and
    ``MSG: pkg/Type`` (rosbag2_cpp's LocalMessageDefinitionSource).  The
    files are read from ``share/<pkg>/msg`` of the installed packages.
    """
    seen = set()

    def append(name, depth):
        if depth <= 0:
            raise RuntimeError('message definition too deep: %s' % name)
        text = _msg_text(name)
        pkg = type_name(name).split('/')[0]
        out = text
        for dep in _dependencies(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            out += '\n' + DEFINITION_SEPARATOR + 'MSG: ' + dep + '\n'
            out += append(dep, depth - 1)
        return out

    return append(type_name(msg_type), 50)


def type_hash(msg_type):
    """RIHS01 type hash of a type from its installed ``.json``, or ''."""
    name = type_name(msg_type)
    pkg, _, cls = name.split('/')
    try:
        path = os.path.join(_share_dir(pkg), 'msg', cls + '.json')
        with open(path, encoding='utf-8') as f:
            hashes = json.load(f).get('type_hashes', [])
    except (OSError, LookupError, ValueError, ImportError):
        return ''
    for h in hashes:
        if h.get('type_name') == name:
            return str(h.get('hash_string', ''))
    return ''


_BASIC_SIZE = {
    'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1,
    'int16': 2, 'uint16': 2, 'short': 2, 'unsigned short': 2,
    'int32': 4, 'uint32': 4, 'long': 4, 'unsigned long': 4, 'float': 4,
    'int64': 8, 'uint64': 8, 'long long': 8, 'unsigned long long': 8,
    'double': 8,
}
_PLANS = {}


def _plan(cls):
    """CDR layout of a message class, from its rosidl SLOT_TYPES."""
    if cls in _PLANS:
        return _PLANS[cls]
    from rosidl_parser import definition as d
    ops = []
    for slot in cls.SLOT_TYPES:
        many = None                      # None, 'seq' or an array size
        if isinstance(slot, d.AbstractSequence):
            many, slot = 'seq', slot.value_type
        elif isinstance(slot, d.Array):
            many, slot = slot.size, slot.value_type
        if isinstance(slot, d.BasicType):
            item = ('b', _BASIC_SIZE[slot.typename])
        elif isinstance(slot, d.AbstractString) and not isinstance(
                slot, d.AbstractWString):
            item = ('s', None)
        elif isinstance(slot, d.NamespacedType):
            sub = getattr(importlib.import_module(
                '.'.join(slot.namespaces)), slot.name)
            item = ('m', _plan(sub))
        else:
            raise ValueError('unsupported CDR type %r' % slot)
        ops.append((many,) + item)
    _PLANS[cls] = ops
    return ops


def _walk(ops, buf, pos, _u32=struct.Struct('<I').unpack_from):
    """Zero the padding of one message at ``pos``; its end."""
    for many, kind, arg in ops:
        if many == 'seq':
            pad = -pos % 4
            if pad:
                buf[pos:pos + pad] = _ZEROS[pad]
                pos += pad
            count = _u32(buf, pos)[0]
            pos += 4
        else:
            count = 1 if many is None else many
        if kind == 'b':
            if count:
                pad = -pos % arg
                if pad:
                    buf[pos:pos + pad] = _ZEROS[pad]
                pos += pad + arg * count
        elif kind == 's':
            for _ in range(count):
                pad = -pos % 4
                if pad:
                    buf[pos:pos + pad] = _ZEROS[pad]
                    pos += pad
                pos += 4 + _u32(buf, pos)[0]
        else:
            for _ in range(count):
                pos = _walk(arg, buf, pos)
    return pos


_ZEROS = [bytes(i) for i in range(8)]


def cdr_clean(data, msg_type):
    """
    Return a CDR message cut to its real length, padding zeroed.

    ``rclpy.serialization.serialize_message`` (rmw_fastrtps, Jazzy)
    returns the *estimated* size: the real message followed by up to tens
    of bytes of uninitialized memory, and its alignment padding is
    uninitialized too.  Readers that check the size (rosbags) refuse such
    data, and the bag would hold stray process memory.  This walks the
    little-endian CDR (XCDR1) layout of ``msg_type`` and returns the exact
    bytes.  Data it cannot walk (big-endian, wide strings, corrupt) is
    returned unchanged.
    """
    if len(data) < 4 or bytes(data[:2]) != b'\x00\x01':
        return bytes(data)
    try:
        ops = _plan(msg_type if isinstance(msg_type, type)
                    else message_class(msg_type))
        body = bytearray(memoryview(data)[4:])
        end = _walk(ops, body, 0)
    except (ValueError, KeyError, ImportError, AttributeError,
            struct.error):
        return bytes(data)
    # CDR pads a message to a multiple of 4 (rosbag2 data keeps that).
    end += -end % 4
    if end > len(body):
        return bytes(data)
    return bytes(data[:4]) + bytes(body[:end])


def _duration_dict(d):
    ns = getattr(d, 'nanoseconds', d)
    ns = int(ns or 0)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_to_dicts(qos):
    """
    rosbag2 (version 9) ``offered_qos_profiles`` of one rclpy QoSProfile.

    ``None`` gives ``[]`` (rosbag2 then offers its default on playback).
    """
    if qos is None:
        return []

    def policy(p):
        return getattr(p, 'name', str(p)).lower()

    return [{
        'history': policy(qos.history),
        'depth': int(qos.depth),
        'reliability': policy(qos.reliability),
        'durability': policy(qos.durability),
        'deadline': _duration_dict(qos.deadline),
        'lifespan': _duration_dict(qos.lifespan),
        'liveliness': policy(qos.liveliness),
        'liveliness_lease_duration': _duration_dict(
            qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(
            qos.avoid_ros_namespace_conventions),
    }]


def _dump(obj):
    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False,
                          width=1 << 30)


def loop_custom_data(joints, ts_ns, substeps):
    """rosbag2 ``custom_data`` that lets :func:`bag_to_npz` rebuild a run."""
    return {'ff_snap_ros.joints': json.dumps(list(joints)),
            'ff_snap_ros.ts_ns': str(int(ts_ns)),
            'ff_snap_ros.substeps': str(int(substeps))}


# -- writing ------------------------------------------------------------------

class BagWriter:
    """
    One rosbag2 bag (MCAP storage), written as the run goes.

    Not thread-safe: use it from one thread (:class:`BackgroundWriter`
    owns it once it is handed over).

    Parameters
    ----------
    path : str
        The bag folder ``<run>``; it must not exist or be empty.  The data
        file is ``<run>/<run>_0.mcap``.
    chunk_bytes : int
        Close a chunk once it holds this many bytes of messages.
    chunk_span_ns : int
        Close a chunk before a message whose log time is this much after
        the chunk's first (1 s: a chunk covers at most 1 s of the loop).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression (transparent to every MCAP reader).
    custom_data : dict of str, optional
        rosbag2 ``custom_data`` (e.g. :func:`loop_custom_data`).
    ros_distro : str
        ``ros_distro`` of the metadata.
    clean : bool
        Store each message cut to its exact CDR length with zeroed
        padding (:func:`cdr_clean`; rclpy's serializer leaves stray
        bytes), for topics whose type is installed.

    """

    def __init__(self, path, chunk_bytes=1 << 20, chunk_span_ns=10**9,
                 compression='zstd', custom_data=None, ros_distro='jazzy',
                 clean=True):
        path = os.path.abspath(os.fspath(path))
        if os.path.isdir(path) and os.listdir(path):
            raise FileExistsError('bag folder %s exists and is not empty'
                                  % path)
        os.makedirs(path, exist_ok=True)
        self.path = path
        self.name = os.path.basename(path)
        self.file_name = self.name + '_0.mcap'
        self.chunk_bytes = int(chunk_bytes)
        self.chunk_span_ns = int(chunk_span_ns)
        self.custom_data = {str(k): str(v)
                            for k, v in (custom_data or {}).items()}
        self.ros_distro = ros_distro
        self.clean = bool(clean)
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}[compression]
        self._file = open(os.path.join(path, self.file_name), 'wb')
        # Chunks are closed here (flush), never by the library's own size
        # rule, so what is buffered is known exactly.
        self._writer = Writer(self._file, chunk_size=1 << 62,
                              compression=comp)
        self._writer.start(profile='ros2', library='ff_snap_ros recording')
        self.topics = {}            # name -> dict(type, qos, count, id)
        self._schemas = {}          # type -> schema id
        self.message_count = 0
        self.start_ns = None
        self.end_ns = None
        self.chunks = 0
        self._pending = 0           # message bytes in the open chunk
        self._chunk_start = None    # log time of the open chunk's first
        self.closed = False
        self._writer.add_metadata('rosbag2', {
            'serialized_metadata': _dump(self._metadata_body())})

    # -- set-up --

    def add_topic(self, name, msg_type, qos=None, definition=None):
        """
        Register a topic (before its first message).

        Parameters
        ----------
        name : str
            Topic name, as rosbag2 records it: fully qualified (e.g. a
            subscription's ``topic_name``).
        msg_type : type, message or str
            Message type (class, instance or ``'pkg/msg/Type'``).
        qos : rclpy.qos.QoSProfile, optional
            The publisher's offered QoS, recorded for ``ros2 bag play``.
        definition : str, optional
            Schema text; default :func:`message_definition`.

        """
        if name in self.topics:
            raise ValueError('topic %s already registered' % name)
        tname = type_name(msg_type)
        if tname not in self._schemas:
            text = definition if definition is not None \
                else message_definition(tname)
            self._schemas[tname] = self._writer.register_schema(
                tname, 'ros2msg', text.encode())
        qos_list = qos if isinstance(qos, list) else qos_to_dicts(qos)
        thash = type_hash(tname)
        cid = self._writer.register_channel(
            name, 'cdr', self._schemas[tname],
            {'offered_qos_profiles': _dump(qos_list) if qos_list else '',
             'topic_type_hash': thash})
        try:
            cls = message_class(tname) if self.clean else None
        except (ImportError, AttributeError):
            cls = None                  # not installed: written as given
        self.topics[name] = {'type': tname, 'qos': qos_list,
                             'hash': thash, 'count': 0, 'id': cid,
                             'cls': cls}
        return cid

    # -- data --

    @property
    def buffered_bytes(self):
        """Message bytes held in memory (the open chunk)."""
        return self._pending

    @property
    def file_bytes(self):
        """Bytes handed to the data file so far (its size once closed)."""
        return self._size if self.closed else self._file.tell()

    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        """
        Append one message.

        Parameters
        ----------
        topic : str
            A registered topic.
        data : bytes or message
            The CDR-serialized message (``serialize_message`` or a raw
            subscription) or the message itself (serialized here); stored
            cleaned (see ``clean``).
        log_time_ns : int
            Receive time [ns] (rosbag2's log time; e.g. the node clock's
            ``now()`` in the callback).
        publish_time_ns : int, optional
            Send time [ns]; default ``log_time_ns``.

        """
        if self.closed:
            raise ValueError('bag is closed')
        info = self.topics[topic]
        data = _cdr(data)
        if info['cls'] is not None:
            data = cdr_clean(data, info['cls'])
        log_time_ns = int(log_time_ns)
        if self._chunk_start is not None and (
                self._pending >= self.chunk_bytes
                or log_time_ns - self._chunk_start >= self.chunk_span_ns):
            self.flush()
        self._writer.add_message(
            info['id'], log_time_ns, bytes(data),
            log_time_ns if publish_time_ns is None else int(publish_time_ns))
        if self._chunk_start is None:
            self._chunk_start = log_time_ns
        self._pending += len(data)
        info['count'] += 1
        self.message_count += 1
        self.start_ns = log_time_ns if self.start_ns is None \
            else min(self.start_ns, log_time_ns)
        self.end_ns = log_time_ns if self.end_ns is None \
            else max(self.end_ns, log_time_ns)

    def flush(self, fsync=False):
        """Close the open chunk and hand everything to the OS."""
        if self.closed:
            return
        if self._chunk_start is not None:
            self.chunks += 1
        self._writer.flush()
        self._pending = 0
        self._chunk_start = None
        if fsync:
            os.fsync(self._file.fileno())

    # -- closing --

    def _metadata_body(self):
        start = self.start_ns or 0
        duration = (self.end_ns - self.start_ns) if self.start_ns is not None \
            else 0
        topics = [{'topic_metadata': {
            'name': name, 'type': t['type'], 'serialization_format': 'cdr',
            'offered_qos_profiles': t['qos'],
            'type_description_hash': t['hash']},
            'message_count': t['count']}
            for name, t in self.topics.items()]
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{'path': self.file_name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': self.message_count}],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': self.ros_distro,
        }

    def metadata(self):
        """Return the content of ``metadata.yaml`` as it stands now."""
        return {'rosbag2_bagfile_information': self._metadata_body()}

    def close(self):
        """
        Finish the bag; return the path of ``metadata.yaml``.

        The last chunk, the ``rosbag2`` metadata record and the summary
        section are written and fsync'ed, then ``metadata.yaml`` is
        written atomically.  Idempotent.
        """
        meta = os.path.join(self.path, 'metadata.yaml')
        if self.closed:
            return meta
        self.flush()
        body = self._metadata_body()
        self._writer.add_metadata('rosbag2',
                                  {'serialized_metadata': _dump(body)})
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._size = self._file.tell()
        self._file.close()
        self.closed = True
        from ff_snap_ros.records import atomic_write
        text = _dump({'rosbag2_bagfile_information': body}).encode()
        atomic_write(meta, lambda f: f.write(text))
        return meta

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _cdr(data):
    """Return a message's CDR bytes: bytes as given, a message serialized."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return data
    from rclpy.serialization import serialize_message
    return serialize_message(data)


def _queued_cdr(topics, topic, data):
    """Return what a queued writer queues: the bytes of a registered topic."""
    if topic not in topics:
        raise KeyError('topic %s is not registered on the bag' % topic)
    return _cdr(data)


class BackgroundWriter:
    """
    A :class:`BagWriter` fed through a bounded queue by any thread.

    :meth:`submit` only serializes (if given a message) and appends to a
    queue: O(1), no file I/O, never blocks on the disk.  A daemon thread
    writes the queued messages, flushes (closes the chunk) at least every
    ``flush_period`` seconds while data arrives, and on :meth:`close`
    writes everything still queued and closes the bag.  When the queue
    holds ``max_queue`` messages or ``max_queue_bytes`` bytes, a further
    message is dropped and counted (``stats()['dropped']``), never lost
    silently.  A write error (e.g. a full disk) is kept in ``error``; from
    then on messages are counted as dropped.

    Parameters
    ----------
    bag : BagWriter
        With its topics registered; owned by this object from now on.
    max_queue : int
        Messages the queue may hold.
    max_queue_bytes : int
        Bytes the queue may hold.
    flush_period : float
        Longest time [s] between flushes while data arrives.

    """

    def __init__(self, bag, max_queue=100_000, max_queue_bytes=256 << 20,
                 flush_period=1.0):
        self.bag = bag
        self.max_queue = int(max_queue)
        self.max_queue_bytes = int(max_queue_bytes)
        self.flush_period = float(flush_period)
        self._queue = deque()
        self._queued_bytes = 0
        self._cond = threading.Condition()
        self._stop = False
        self._flush_requests = 0
        self._flushes_done = 0
        self.submitted = 0
        self.written = 0
        self.dropped = 0
        self.flushes = 0
        self.error = None
        self._file_bytes = bag.file_bytes
        self._buffered = 0
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name='bag-writer')
        self._thread.start()

    def submit(self, topic, data, log_time_ns, publish_time_ns=None):
        """
        Queue one message; False if it was dropped (and counted).

        ``data`` is the serialized message or the message, which is then
        serialized here (so a reused message may be changed right after).
        ``topic`` must be registered on the bag (else ``KeyError``).
        """
        data = _queued_cdr(self.bag.topics, topic, data)
        n = len(data)
        with self._cond:
            self.submitted += 1
            if (self._stop or self.error is not None
                    or len(self._queue) >= self.max_queue
                    or self._queued_bytes + n > self.max_queue_bytes):
                self.dropped += 1
                return False
            self._queue.append((topic, data, log_time_ns, publish_time_ns))
            self._queued_bytes += n
            if len(self._queue) == 1:
                self._cond.notify()
        return True

    def stats(self):
        """Counters: queued, queued_bytes, written, dropped, bytes, ..."""
        with self._cond:
            return {'submitted': self.submitted,
                    'queued': len(self._queue),
                    'queued_bytes': self._queued_bytes,
                    'written': self.written,
                    'dropped': self.dropped,
                    'bytes': self._file_bytes,
                    'buffered_bytes': self._buffered,
                    'flushes': self.flushes,
                    'error': None if self.error is None
                    else repr(self.error)}

    def flush(self, timeout=None):
        """Write and flush everything queued so far; wait for it."""
        with self._cond:
            self._flush_requests += 1
            target = self._flush_requests
            self._cond.notify()
            return self._cond.wait_for(
                lambda: self._flushes_done >= target
                or not self._thread.is_alive(), timeout)

    def close(self, timeout=None):
        """Write everything queued, close the bag; path of metadata.yaml."""
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(timeout)
        if self.error is not None:
            raise self.error
        return os.path.join(self.bag.path, 'metadata.yaml')

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _run(self):
        bag = self.bag
        last_flush = time.monotonic()
        dirty = False
        while True:
            with self._cond:
                while not (self._queue or self._stop
                           or self._flush_requests > self._flushes_done):
                    wait = None
                    if dirty:
                        wait = last_flush + self.flush_period \
                            - time.monotonic()
                        if wait <= 0:
                            break
                    self._cond.wait(wait)
                batch = list(self._queue)
                self._queue.clear()
                self._queued_bytes = 0
                stop = self._stop
                flush_to = self._flush_requests
            done = flushed = 0
            try:
                if self.error is None:
                    for item in batch:
                        bag.write(*item)
                        done += 1
                    dirty = dirty or done > 0
                    now = time.monotonic()
                    if dirty and (stop or flush_to > self._flushes_done
                                  or now - last_flush >= self.flush_period):
                        bag.flush()
                        last_flush, dirty, flushed = now, False, 1
                    if stop:
                        bag.close()
            except Exception as exc:  # kept for stats() and close()
                self.error = exc
            with self._cond:
                self.written += done
                self.dropped += len(batch) - done
                self.flushes += flushed
                self._file_bytes = bag.file_bytes
                self._buffered = bag.buffered_bytes
                self._flushes_done = flush_to
                self._cond.notify_all()
            if stop:
                return


class _BagInfo:
    """What the parent knows of a bag written by the writer process."""

    def __init__(self, path, topics):
        self.path = path
        self.name = os.path.basename(path)
        self.topics = {name: {'type': tname, 'count': 0}
                       for name, tname, _ in topics}


class WriterProcess:
    """
    A child process that writes this process's bags (one, shared).

    The MCAP encoding, the CDR cleaning and the compression of a bag cost
    about 25 us per message of Python; in a process that also runs the
    loop's nodes, a writer thread takes that from them (one interpreter
    lock).  Here they run in a process of their own, started once (a new
    interpreter, ``python -c``: never a fork of a process with DDS
    threads, and not multiprocessing's spawn, which runs the caller's main
    script again) and shared by every :class:`ProcessWriter` of this
    process.  Messages go to it in
    batches every ``period`` seconds over a pipe, by a sender thread; a
    reader thread takes its replies.  If this process dies the writer
    sees the pipe close and closes every open bag; if the writer dies,
    every open bag reports the error and counts what follows as dropped.
    """

    _instance = None
    _guard = threading.Lock()

    @classmethod
    def shared(cls):
        """Return this process's writer process (started on first use)."""
        with cls._guard:
            inst = cls._instance
            if inst is None or not inst.alive:
                inst = cls._instance = cls()
            return inst

    def __init__(self, period=0.01):
        import atexit
        import subprocess
        from multiprocessing.connection import Connection
        self.period = float(period)
        to_child = os.pipe()
        from_child = os.pipe()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            p for p in sys.path if p))
        code = ('import sys; from ff_snap_ros.recording import '
                '_serve_bags_on; _serve_bags_on(%d, %d)'
                % (to_child[0], from_child[1]))
        self._proc = subprocess.Popen(
            [sys.executable, '-c', code], env=env, close_fds=True,
            pass_fds=(to_child[0], from_child[1]), stdin=subprocess.DEVNULL)
        os.close(to_child[0])
        os.close(from_child[1])
        self._out = Connection(to_child[1], readable=False)
        self._in = Connection(from_child[0], writable=False)
        self.alive = True
        self.error = None
        self._send = threading.Lock()       # one sender on the pipe
        self._cond = threading.Condition()
        self._handles = {}                  # bag id -> ProcessWriter
        self._replies = {}                  # token -> payload
        self._tokens = iter(range(1, 1 << 62))
        self._wake = threading.Event()
        threading.Thread(target=self._read, daemon=True,
                         name='bag-writer-replies').start()
        threading.Thread(target=self._ship_loop, daemon=True,
                         name='bag-writer-sender').start()
        # Before multiprocessing's own exit handler (atexit runs the last
        # registered first): the writer ends when asked, not terminated.
        atexit.register(self.stop)

    def stop(self, timeout=60.0):
        """End the writer process (it closes any bag still open)."""
        import subprocess
        with self._send:
            if self.alive:
                self._post(('exit',))
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(5.0)
        self._died(EOFError('stopped'))
        for conn in (self._out, self._in):
            try:
                conn.close()
            except OSError:
                pass

    # -- used by ProcessWriter --

    def request(self, handle, kind, timeout, *args):
        """Ship the bag's queued messages, then ``kind``; wait for the reply."""
        with self._cond:
            token = next(self._tokens)
        with self._send:
            self._ship(handle)
            self._post((kind, handle.bid, token) + args)
        with self._cond:
            self._cond.wait_for(lambda: token in self._replies
                                or not self.alive, timeout)
            return self._replies.pop(token, None)

    def register(self, handle):
        """Register a handle; return its bag id."""
        with self._cond:
            bid = next(self._tokens)
            self._handles[bid] = handle
        return bid

    def forget(self, handle):
        """Drop a closed handle."""
        with self._cond:
            self._handles.pop(handle.bid, None)

    def wake(self):
        """Ship soon (a batch is full)."""
        self._wake.set()

    # -- threads --

    def _post(self, item):
        try:
            self._out.send(item)
        except (OSError, ValueError, EOFError) as exc:
            self._died(exc)

    def _ship(self, handle):
        batch = handle.take_batch()
        if batch:
            self._post(('msgs', handle.bid, batch))

    def _ship_loop(self):
        while self.alive:
            self._wake.wait(self.period)
            self._wake.clear()
            with self._cond:
                handles = list(self._handles.values())
            with self._send:
                for h in handles:
                    self._ship(h)

    def _read(self):
        while True:
            try:
                kind, key, payload = self._in.recv()
            except (EOFError, OSError) as exc:
                self._died(exc)
                return
            with self._cond:
                if kind == 'reply':
                    self._replies[key] = payload
                else:                      # 'stats' of bag ``key``
                    h = self._handles.get(key)
                    if h is not None:
                        h.child_stats = payload
                self._cond.notify_all()

    def _died(self, exc):
        with self._cond:
            if self.alive:
                self.alive = False
                self.error = RuntimeError('the bag writer process ended: %r'
                                          % (exc,))
            self._cond.notify_all()


class ProcessWriter:
    """
    A bag written by the :class:`WriterProcess`; the API of BackgroundWriter.

    :meth:`submit` appends to a queue (O(1), no I/O, no encoding of what
    is already bytes), bounded by ``max_queue`` messages and
    ``max_queue_bytes`` bytes; beyond, a message is dropped and counted,
    never lost silently.  The writer process flushes the bag (closes the
    chunk) at least every ``flush_period`` seconds while data arrives, so
    a crash of either process loses at most about that much.  Opening
    waits for the writer process to create the bag (so a bad folder is an
    error here, at once); ``bag`` has the bag's ``path`` and, after
    :meth:`close`, its ``topics`` with their message counts.

    Parameters
    ----------
    path : str
        The bag folder (see :class:`BagWriter`).
    topics : list of (name, type, qos)
        Topic name, message type (class or ``'pkg/msg/Type'``) and the
        publisher's QoS (an rclpy QoSProfile or rosbag2 dicts).
    custom_data : dict, optional
        As :class:`BagWriter`.
    max_queue, max_queue_bytes, flush_period :
        As :class:`BackgroundWriter`.
    timeout : float
        Longest wait for the writer process to open the bag [s].

    """

    def __init__(self, path, topics, custom_data=None, max_queue=100_000,
                 max_queue_bytes=256 << 20, flush_period=1.0, timeout=60.0):
        path = os.path.abspath(os.fspath(path))
        topics = [(name, type_name(t), q if isinstance(q, list)
                   else qos_to_dicts(q)) for name, t, q in topics]
        self.bag = _BagInfo(path, topics)
        self.max_queue = int(max_queue)
        self.max_queue_bytes = int(max_queue_bytes)
        self._lock = threading.Lock()
        self._queue = []
        self._queued_bytes = 0
        self.submitted = 0
        self.dropped = 0
        self.child_stats = {}
        self.error = None
        self._closed = False
        self._service = WriterProcess.shared()
        self.bid = self._service.register(self)
        reply = self._service.request(
            self, 'open', timeout, path, topics, custom_data or {},
            float(flush_period))
        if reply is None or reply.get('error'):
            self._service.forget(self)
            why = reply.get('error') if reply else (
                self._service.error or 'no answer in %.0f s' % timeout)
            raise OSError('bag %s could not be opened: %s' % (path, why))

    def submit(self, topic, data, log_time_ns, publish_time_ns=None):
        """Queue one message; False if it was dropped (and counted)."""
        data = _queued_cdr(self.bag.topics, topic, data)
        n = len(data)
        with self._lock:
            self.submitted += 1
            if (self._closed or not self._service.alive
                    or len(self._queue) >= self.max_queue
                    or self._queued_bytes + n > self.max_queue_bytes):
                self.dropped += 1
                return False
            self._queue.append((topic, bytes(data), int(log_time_ns),
                                publish_time_ns))
            self._queued_bytes += n
            # Wake the sender once, as the batch fills (not at each
            # message after: setting an Event costs more than the rest).
            full = len(self._queue) == 512
        if full:
            self._service.wake()
        return True

    def take_batch(self):
        """Hand the queued messages over (the sender thread)."""
        with self._lock:
            batch, self._queue = self._queue, []
            self._queued_bytes = 0
        return batch

    def stats(self):
        """Counters: as :meth:`BackgroundWriter.stats`."""
        c = self.child_stats
        with self._lock:
            error = self.error or c.get('error') or (
                None if self._service.alive else repr(self._service.error))
            return {'submitted': self.submitted,
                    'queued': len(self._queue),
                    'queued_bytes': self._queued_bytes,
                    'written': c.get('written', 0),
                    'dropped': self.dropped + c.get('dropped', 0),
                    'bytes': c.get('bytes', 0),
                    'buffered_bytes': c.get('buffered_bytes', 0),
                    'flushes': c.get('flushes', 0),
                    'error': None if error is None else str(error)}

    def flush(self, timeout=None):
        """Write and flush everything queued so far; wait for it."""
        reply = self._service.request(self, 'flush', timeout)
        if reply is not None:
            self.child_stats = reply
        return reply is not None

    def close(self, timeout=None):
        """Write everything queued, close the bag; path of metadata.yaml."""
        with self._lock:
            if self._closed:
                return os.path.join(self.bag.path, 'metadata.yaml')
            self._closed = True
        reply = self._service.request(self, 'close', timeout)
        self._service.forget(self)
        if reply is None:
            self.error = self._service.error or TimeoutError(
                'the bag writer did not close %s in time' % self.bag.path)
            raise self.error
        self.child_stats = reply
        for name, count in reply.get('counts', {}).items():
            self.bag.topics[name]['count'] = count
        if reply.get('error'):
            raise OSError('bag %s: %s' % (self.bag.path, reply['error']))
        return os.path.join(self.bag.path, 'metadata.yaml')

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _bag_stats(bag, state):
    return {'written': state['written'], 'dropped': state['dropped'],
            'bytes': bag.file_bytes, 'buffered_bytes': bag.buffered_bytes,
            'flushes': state['flushes'], 'error': state['error']}


def _serve_bags_on(read_fd, write_fd):
    """Entry of the writer process (:class:`WriterProcess`)."""
    from multiprocessing.connection import Connection
    _serve_bags(Connection(read_fd, writable=False),
                Connection(write_fd, readable=False))


def _serve_bags(conn, pipe_out):
    """Serve the writer process: open, write, flush, close bags on request."""
    import signal
    # The parent decides when a bag ends (a Ctrl-C or a SIGTERM to the
    # process group must not cut the bags the parent is still closing);
    # when the parent is gone, the pipe closes and every bag is closed.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    bags = {}                     # bag id -> (BagWriter, state)

    def reply(token, payload):
        try:
            pipe_out.send(('reply', token, payload))
        except (OSError, ValueError):
            pass

    def flush(bid):
        bag, st = bags[bid]
        try:
            bag.flush()
            st['flushes'] += 1
        except Exception as exc:  # kept and reported
            st['error'] = st['error'] or repr(exc)
        st['dirty'] = False
        st['last_flush'] = time.monotonic()

    while True:
        try:
            ready = conn.poll(0.1)
            item = conn.recv() if ready else None
        except (EOFError, OSError):
            item = ('exit',)
        now = time.monotonic()
        if item is not None:
            kind = item[0]
            if kind == 'exit':
                for bag, st in bags.values():
                    try:
                        bag.close()
                    except Exception:  # nothing left to tell
                        pass
                return
            bid = item[1]
            if kind != 'open' and bid not in bags:
                if kind in ('flush', 'close'):
                    reply(item[2], {'error': 'no open bag %d' % bid})
                continue
            if kind == 'open':
                token, path, topics, custom, period = item[2:]
                try:
                    bag = BagWriter(path, custom_data=custom)
                    for name, tname, qos in topics:
                        bag.add_topic(name, tname, qos)
                    bags[bid] = (bag, dict(written=0, dropped=0, flushes=0,
                                           error=None, dirty=False,
                                           period=period, last_flush=now))
                    reply(token, {'error': None})
                except Exception as exc:  # the parent raises it
                    reply(token, {'error': repr(exc)})
            elif kind == 'msgs':
                bag, st = bags[bid]
                for msg in item[2]:
                    if st['error'] is None:
                        try:
                            bag.write(*msg)
                            st['written'] += 1
                            st['dirty'] = True
                            continue
                        except Exception as exc:  # e.g. a full disk
                            st['error'] = repr(exc)
                    st['dropped'] += 1
            elif kind == 'flush':
                flush(bid)
                reply(item[2], _bag_stats(*bags[bid]))
            elif kind == 'close':
                bag, st = bags.pop(bid)
                try:
                    bag.close()
                except Exception as exc:  # reported to close()
                    st['error'] = st['error'] or repr(exc)
                out = _bag_stats(bag, st)
                out['counts'] = {n: t['count'] for n, t in bag.topics.items()}
                reply(item[2], out)
        for bid, (bag, st) in bags.items():
            if st['dirty'] and now - st['last_flush'] >= st['period']:
                flush(bid)
                try:
                    pipe_out.send(('stats', bid, _bag_stats(bag, st)))
                except (OSError, ValueError):
                    pass


def close_run(writer, json_path, summary):
    """
    Close a run's bag, then write its JSON summary; the JSON's path.

    The order is the contract: the bag is closed first (last chunk,
    summary section, fsync, ``metadata.yaml``), then ``summary`` -- with
    the writer's counters added under ``'recording'`` -- is written
    atomically by :func:`ff_snap_ros.records.save_json`.  A JSON file
    therefore always describes a complete bag.  ``writer`` is a
    :class:`BackgroundWriter` or a :class:`BagWriter`.
    """
    from ff_snap_ros.records import save_json
    if isinstance(writer, (BackgroundWriter, ProcessWriter)):
        writer.close()
        stats = writer.stats()
        bag = writer.bag
    else:
        writer.close()
        bag, stats = writer, {'written': writer.message_count,
                              'dropped': 0, 'bytes': writer.file_bytes}
    summary = dict(summary)
    summary['recording'] = {
        'bag': bag.path, 'messages': {n: t['count']
                                      for n, t in bag.topics.items()},
        'written': stats['written'], 'dropped': stats['dropped'],
        'bytes': stats['bytes']}
    return save_json(json_path, summary)


# -- reading ------------------------------------------------------------------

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


# -- bag -> NPZ ---------------------------------------------------------------

class _Rows:
    """Fixed-size rows appended to a temp file; the k of each in memory."""

    def __init__(self, folder, name, shape):
        self.shape = tuple(shape)
        self.path = os.path.join(folder, name + '.bin')
        self._f = open(self.path, 'wb')
        self.ks = []

    def append(self, k, row):
        self._f.write(np.ascontiguousarray(row, dtype=float).tobytes())
        self.ks.append(k)

    def finish(self):
        """Memory map of the rows and the row of each k (the last wins)."""
        self._f.close()
        n = len(self.ks)
        data = np.memmap(self.path, dtype=float, mode='r',
                         shape=(n,) + self.shape) if n else \
            np.zeros((0,) + self.shape)
        where = {k: i for i, k in enumerate(self.ks)}
        return data, where


def _role(topic):
    return topic.rstrip('/').rsplit('/', 1)[-1]


def _write_member(zf, name, shape, dtype, blocks):
    """One .npy member of an NPZ, written block by block."""
    with zf.open(name + '.npy', 'w', force_zip64=True) as f:
        np.lib.format.write_array_header_1_0(f, {
            'descr': np.lib.format.dtype_to_descr(np.dtype(dtype)),
            'fortran_order': False, 'shape': tuple(shape)})
        for b in blocks:
            f.write(np.ascontiguousarray(b, dtype=dtype).tobytes())


def _fine_grid(msg, joints, ts_ns, n):
    """Joints, Ts [ns] and N from a fine-grid message (no custom_data)."""
    from ff_snap_ros import interfaces as itf
    if hasattr(msg, 'layout'):
        dims = msg.layout.dim
        if len(dims) != 4 or len(msg.data) < itf.COMPACT_HEADER or \
                not dims[2].label.startswith('joint:'):
            raise ValueError('not a compact fine-grid message')
        step = msg.data[1]
        if not (math.isfinite(step) and step == int(step) and step > 0):
            raise ValueError('compact fine-grid message without a valid Ts')
        ts_ns, n = ts_ns or int(step), n or int(dims[1].size)
        if n < 1 or ts_ns % n:
            raise ValueError('compact fine-grid message: %d points do not '
                             'divide Ts = %d ns' % (n, ts_ns))
        return (joints or dims[2].label[len('joint:'):].split(','), ts_ns,
                n)
    joints = joints or list(msg.joint_names)
    if n is None:
        raise ValueError('the trajectory layout needs the substeps in the '
                         'custom_data (a message may carry several periods)')
    if ts_ns is None:
        if n < 2 or len(msg.points) < 2:
            raise ValueError('one point per period: Ts must be in the '
                             'custom_data')
        ts_ns = n * itf.duration_ns(msg.points[1].time_from_start)
    return joints, ts_ns, n


def bag_to_npz(bag, npz_path=None, block=4096, last=None):
    """
    Convert a recorded run into the NPZ schema of :mod:`ff_snap_ros.records`.

    The arrays are those :meth:`LoggerNode.arrays` builds from the same
    messages: periods with both ``reference_fine`` and ``output_fine``,
    relative to the first; ``y``, ``u``, ``u_ff`` from ``joint_states``,
    ``feedforward_stamped`` and ``effort_command_stamped`` (nan where
    missing); ``e_fine = r_fine - y_fine``; ``phase`` classified over the
    whole run.  Topics are matched by their last name component.  Joints,
    Ts and N come from the bag's ``custom_data``
    (:func:`loop_custom_data`), else from the first fine-grid message.

    ``last``: the run's last sample index (the logger's): periods after it
    that are in the bag (a fine-grid message carries several periods, and
    the run may end inside one) are left out.

    Memory stays bounded: rows are spooled to temporary files and the NPZ
    members are written block by block.  A truncated bag is converted up
    to its last complete chunk.  Returns the NPZ path (default
    ``<bag>.npz`` beside the bag folder).
    """
    from ff_snap_ros import interfaces as itf
    from ff_snap_ros.records import atomic_write
    bag = os.path.abspath(os.fspath(bag))
    if npz_path is None:
        npz_path = bag.rstrip(os.sep) + '.npz'
    info = read_bag_info(bag)
    custom = info['custom_data']
    joints = json.loads(custom['ff_snap_ros.joints']) \
        if 'ff_snap_ros.joints' in custom else None
    ts_ns = int(custom.get('ff_snap_ros.ts_ns', 0)) or None
    n = int(custom.get('ff_snap_ros.substeps', 0)) or None
    roles = ('reference_fine', 'output_fine', 'joint_states',
             'feedforward_stamped', 'effort_command_stamped')
    topics = [t for t in info['topics'] if _role(t) in roles]
    fields = {'joint_states': ('y', 'position'),
              'feedforward_stamped': ('u_ff', 'effort'),
              'effort_command_stamped': ('u', 'effort')}
    with tempfile.TemporaryDirectory(prefix='bag_to_npz-') as tmp:
        rows = {}
        rejected = 0
        for topic, msg, _ in read_messages(bag, topics):
            role = _role(topic)
            if joints is None or ts_ns is None or n is None:
                if role not in ('reference_fine', 'output_fine'):
                    continue       # the grid is not known yet
                try:
                    joints, ts_ns, n = _fine_grid(msg, joints, ts_ns, n)
                except ValueError:
                    rejected += 1
                    continue
            j = len(joints)
            h_ns = ts_ns // n
            try:
                if role in fields:
                    key, field = fields[role]
                    k, v = itf.unpack_joint_values(msg, joints, ts_ns, field)
                    vs, shape = [v], (j,)
                elif role == 'reference_fine':
                    # r, r', r'' per point: (N, J, 3) -> (N, 3, J).
                    k, v = itf.unpack_fine(msg, joints, ts_ns, h_ns,
                                           derivatives=3)
                    v = np.transpose(v.reshape(-1, n, j, 3), (0, 1, 3, 2))
                    key, vs, shape = role, v, (n, 3, j)
                else:
                    k, v = itf.unpack_fine(msg, joints, ts_ns, h_ns)
                    key, vs, shape = role, v.reshape(-1, n, j), (n, j)
            except (itf.InterfaceError, ValueError):
                rejected += 1
                continue
            if key not in rows:
                rows[key] = _Rows(tmp, key, shape)
            for i, v in enumerate(vs):
                rows[key].append(k + i, v)
        if 'reference_fine' not in rows or 'output_fine' not in rows:
            raise ValueError('%s has no period with both reference_fine and '
                             'output_fine' % bag)
        ref, ref_at = rows['reference_fine'].finish()
        out, out_at = rows['output_fine'].finish()
        ks = np.array(sorted(k for k in ref_at if k in out_at and (
            last is None or k <= last)), dtype=int)
        if not ks.size:
            raise ValueError('%s has no period with both reference_fine and '
                             'output_fine' % bag)
        k0 = int(ks[0])
        rel = ks - k0
        ts = ts_ns / 1e9
        ri = np.array([ref_at[k] for k in ks])
        oi = np.array([out_at[k] for k in ks])
        per_k = {}
        for key in ('y', 'u', 'u_ff'):
            a = np.full((j, ks.size), np.nan)
            if key in rows:
                data, at = rows[key].finish()
                for i, k in enumerate(ks):
                    if k in at:
                        a[:, i] = data[at[k]]
            per_k[key] = a
        m = ks.size * n

        def fine(src, idx, c=None):
            # Row jj of (J, K N): period after period, block by block.
            def gen():
                for jj in range(j):
                    for b0 in range(0, idx.size, block):
                        sel = src[idx[b0:b0 + block]]
                        sel = sel[:, :, c, jj] if c is not None \
                            else sel[:, :, jj]
                        yield sel.reshape(-1)
            return gen()

        def diff_blocks():
            for jj in range(j):
                for b0 in range(0, ks.size, block):
                    r = ref[ri[b0:b0 + block]][:, :, 0, jj]
                    y = out[oi[b0:b0 + block]][:, :, jj]
                    yield (r - y).reshape(-1)

        vmax = amax = 0.0
        for b0 in range(0, ks.size, block):
            blk = np.abs(ref[ri[b0:b0 + block]])
            vmax = max(vmax, float(blk[:, :, 1].max(initial=0.0)))
            amax = max(amax, float(blk[:, :, 2].max(initial=0.0)))

        def phase_blocks():
            vtol = 1e-9 * max(vmax, 1e-300)
            atol = 1e-9 * max(amax, 1e-300)
            for jj in range(j):
                for b0 in range(0, ks.size, block):
                    blk = np.abs(ref[ri[b0:b0 + block]])
                    lab = np.full(blk.shape[:2], 2, dtype=np.int8)
                    lab[blk[:, :, 1, jj] > vtol] = 1
                    lab[blk[:, :, 2, jj] > atol] = 0
                    yield lab.reshape(-1)

        def t_fine_blocks():
            for b0 in range(0, ks.size, block):
                r = rel[b0:b0 + block]
                yield (r[:, None] * ts + np.arange(n)[None, :]
                       * (ts / n)).reshape(-1)

        def write(f):
            with zipfile.ZipFile(f, 'w', zipfile.ZIP_STORED,
                                 allowZip64=True) as zf:
                small = dict(joints=np.array(joints), ts=np.float64(ts),
                             substeps=np.int64(n), first_index=np.int64(k0),
                             k=rel, t=rel * ts)
                for key, val in small.items():
                    with zf.open(key + '.npy', 'w', force_zip64=True) as mf:
                        np.lib.format.write_array(mf, np.asanyarray(val),
                                                  allow_pickle=False)
                _write_member(zf, 't_fine', (m,), float, t_fine_blocks())
                for key, src, idx, c in (('r_fine', ref, ri, 0),
                                         ('v_fine', ref, ri, 1),
                                         ('a_fine', ref, ri, 2),
                                         ('y_fine', out, oi, None)):
                    _write_member(zf, key, (j, m), float, fine(src, idx, c))
                _write_member(zf, 'e_fine', (j, m), float, diff_blocks())
                _write_member(zf, 'phase', (j, m), np.int8, phase_blocks())
                for key, val in per_k.items():
                    with zf.open(key + '.npy', 'w', force_zip64=True) as mf:
                        np.lib.format.write_array(mf, val, allow_pickle=False)

        atomic_write(npz_path, write)
    if rejected:
        print('bag_to_npz: %d messages did not follow their layout and were'
              ' skipped' % rejected, file=sys.stderr)
    return npz_path


def main(argv=None):
    """Console script ``bag_to_npz``: convert recorded bags to NPZ."""
    parser = argparse.ArgumentParser(
        prog='bag_to_npz', description='Convert an ff_snap_ros run bag '
        '(rosbag2, MCAP) into the NPZ schema of ff_snap_ros.records.')
    parser.add_argument('bag', help='bag folder (or .mcap file)')
    parser.add_argument('-o', '--output', help='NPZ path (default: '
                        '<bag>.npz)')
    parser.add_argument('--recover', action='store_true', help='first '
                        'make a truncated bag complete (rewrites it)')
    args = parser.parse_args(argv)
    if args.recover:
        print('recovered %d messages' % recover(args.bag))
    print(bag_to_npz(args.bag, args.output))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
