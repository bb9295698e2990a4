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
The writer process: a child interpreter that writes this process's bags.

:class:`WriterProcess` is the parent's side (pipes, a sender and a
reader thread), :func:`_serve_bags` the child's loop; a
:class:`.writers.ProcessWriter` is one bag written this way.
"""

import os
import sys
import threading
import time

from ff_snap_ros.recording.bag import BagWriter

__all__ = ['WriterProcess']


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
        code = ('import sys; from ff_snap_ros.recording.process import '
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
    server = _BagServer(pipe_out)
    while True:
        try:
            ready = conn.poll(0.1)
            item = conn.recv() if ready else None
        except (EOFError, OSError):
            item = ('exit',)
        now = time.monotonic()
        if item is not None:
            if item[0] == 'exit':
                server.close_all()
                return
            if not server.handle(item, now):
                continue
        server.flush_due(now)


class _BagServer:
    """The writer process's open bags and what it does with them."""

    def __init__(self, pipe_out):
        self.pipe_out = pipe_out
        self.bags = {}                # bag id -> (BagWriter, state)

    def reply(self, token, payload):
        """Send the reply to a request (a parent gone is no error here)."""
        try:
            self.pipe_out.send(('reply', token, payload))
        except (OSError, ValueError):
            pass

    def handle(self, item, now):
        """Do one request; False if it named no open bag."""
        kind, bid = item[0], item[1]
        if kind != 'open' and bid not in self.bags:
            if kind in ('flush', 'close'):
                self.reply(item[2], {'error': 'no open bag %d' % bid})
            return False
        do = {'open': self._open, 'msgs': self._write,
              'flush': self._flush, 'close': self._close}.get(kind)
        if do is not None:
            do(bid, now, *item[2:])
        return True

    def _open(self, bid, now, token, path, topics, custom, period):
        try:
            bag = BagWriter(path, custom_data=custom)
            for name, tname, qos in topics:
                bag.add_topic(name, tname, qos)
            self.bags[bid] = (bag, dict(written=0, dropped=0, flushes=0,
                                        error=None, dirty=False,
                                        period=period, last_flush=now))
            self.reply(token, {'error': None})
        except Exception as exc:  # the parent raises it
            self.reply(token, {'error': repr(exc)})

    def _write(self, bid, now, msgs):
        bag, st = self.bags[bid]
        for msg in msgs:
            if st['error'] is None:
                try:
                    bag.write(*msg)
                    st['written'] += 1
                    st['dirty'] = True
                    continue
                except Exception as exc:  # e.g. a full disk
                    st['error'] = repr(exc)
            st['dropped'] += 1

    def _flush(self, bid, now, token):
        self.flush(bid)
        self.reply(token, _bag_stats(*self.bags[bid]))

    def _close(self, bid, now, token):
        bag, st = self.bags.pop(bid)
        try:
            bag.close()
        except Exception as exc:  # reported to close()
            st['error'] = st['error'] or repr(exc)
        out = _bag_stats(bag, st)
        out['counts'] = {n: t['count'] for n, t in bag.topics.items()}
        self.reply(token, out)

    def flush(self, bid):
        """Flush one bag (close its chunk); an error is kept, reported."""
        bag, st = self.bags[bid]
        try:
            bag.flush()
            st['flushes'] += 1
        except Exception as exc:  # kept and reported
            st['error'] = st['error'] or repr(exc)
        st['dirty'] = False
        st['last_flush'] = time.monotonic()

    def flush_due(self, now):
        """Flush every bag whose flush period has passed; send its stats."""
        for bid, (bag, st) in self.bags.items():
            if st['dirty'] and now - st['last_flush'] >= st['period']:
                self.flush(bid)
                try:
                    self.pipe_out.send(('stats', bid, _bag_stats(bag, st)))
                except (OSError, ValueError):
                    pass

    def close_all(self):
        """Close every open bag (the parent is gone or asked to exit)."""
        for bag, st in self.bags.values():
            try:
                bag.close()
            except Exception:  # nothing left to tell
                pass
