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
The rosbag2 bag format (MCAP storage) and its writer, :class:`BagWriter`.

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
  the truncated file by :func:`.reader.read_messages` (and
  :func:`.reader.recover` writes a complete bag from it).
"""

import importlib
import json
import os
import re
import struct

from mcap.writer import CompressionType, Writer
import yaml

from ff_snap_ros.wire.cdr import type_name

__all__ = [
    'BagWriter', 'DEFINITION_SEPARATOR', 'FINE_TOPICS', 'LOOP_TOPICS',
    'METADATA_VERSION', 'cdr_clean', 'loop_custom_data', 'loop_topics',
    'message_class', 'message_definition', 'qos_to_dicts', 'type_hash',
    'type_name',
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
#: recorded too, but the NPZ schema takes u and u_ff from their blocks
#: (or their stamped twins, in bags that have those).
LOOP_TOPICS = {
    'reference_fine': 'trajectory_msgs/msg/JointTrajectory',
    'output_fine': 'trajectory_msgs/msg/JointTrajectory',
    'error_fine': 'trajectory_msgs/msg/JointTrajectory',
    'joint_states': 'sensor_msgs/msg/JointState',
    'feedforward_block': 'trajectory_msgs/msg/JointTrajectory',
    'effort_command_block': 'trajectory_msgs/msg/JointTrajectory',
    'feedforward_stamped': 'sensor_msgs/msg/JointState',
    'effort_command_stamped': 'sensor_msgs/msg/JointState',
    'feedforward': 'std_msgs/msg/Float64MultiArray',
    'effort_command': 'std_msgs/msg/Float64MultiArray',
}
#: The topics of the fine grid (their type is the ``fine_layout``'s).
FINE_TOPICS = ('reference_fine', 'output_fine', 'error_fine')


def loop_topics(layout):
    """Return :data:`LOOP_TOPICS` with the fine grids in ``layout``."""
    from ff_snap_ros.wire import layouts as itf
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
        from ff_snap_ros.recording.records import atomic_write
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
