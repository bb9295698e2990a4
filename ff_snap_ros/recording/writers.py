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
Queued bag writers: the caller only queues, the file I/O is elsewhere.

:class:`BackgroundWriter` keeps all file I/O off the caller's thread: a
callback only serializes and enqueues (O(1)); a thread writes, flushes at
least every ``flush_period`` s and counts every message it had to drop.
:class:`ProcessWriter` does the same from a child process
(:class:`.process.WriterProcess`, one per process, shared by its bags): the
caller's interpreter only queues bytes, and a killed caller's bags are
still closed by the child.

Order of a run's files (:func:`close_run`): the bag is closed first
(summary, fsync, ``metadata.yaml``), then the JSON summary is written
atomically, so the JSON's presence means the bag is complete on disk.
"""

from collections import deque
import os
import threading
import time

from ff_snap_ros.recording.bag import _cdr, qos_to_dicts, type_name
from ff_snap_ros.recording.process import WriterProcess

__all__ = ['BackgroundWriter', 'ProcessWriter', 'close_run']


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


def close_run(writer, json_path, summary):
    """
    Close a run's bag, then write its JSON summary; the JSON's path.

    The order is the contract: the bag is closed first (last chunk,
    summary section, fsync, ``metadata.yaml``), then ``summary`` -- with
    the writer's counters added under ``'recording'`` -- is written
    atomically by :func:`ff_snap_ros.recording.records.save_json`.  A JSON file
    therefore always describes a complete bag.  ``writer`` is a
    :class:`BackgroundWriter` or a :class:`BagWriter`.
    """
    from ff_snap_ros.recording.records import save_json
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
