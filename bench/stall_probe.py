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
A cyclictest-like probe: whether the CPU is there when a thread asks.

One process per CPU, pinned to it, under ``SCHED_FIFO`` 99 (above every
node of the loop), sleeps to absolute instants ``period`` apart on
``CLOCK_MONOTONIC`` and measures how late it wakes.  Nothing in the guest
but interrupts and the kernel's own non-preemptible work can delay it, so
a wake-up several milliseconds late means the CPU was taken away: by the
hypervisor (the host descheduled the virtual CPU) or by the kernel.  Each
such stall is kept with its instant (``time.monotonic()``, the same clock
in every process) and the CPU's steal ticks (/proc/stat, 10 ms each)
counted since the probe last read them, at most 0.1 s before the stall,
so that the benchmark can set the loop's misses beside the moments the
CPU was gone, and tell the hypervisor's part.

    python bench/stall_probe.py [--seconds 60] [--json]

The probe costs one short wake-up per period per CPU (at 1 ms, 1.7 s of
CPU in 20 s for the two probes here: 4 % of each core).
``cyclictest -t2 -a -p99 -i1000`` (rt-tests) measures the same thing;
this one also says when.
"""

import argparse
import gc
import json
import multiprocessing
import os
import time

#: Wake-ups later than this are kept with their instant [s].
KEEP = 1e-3
#: Bins of the lateness count [s].
BINS = (0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3)


def _steal(cpu):
    """Return the steal ticks of one CPU (/proc/stat)."""
    with open('/proc/stat') as f:
        for line in f:
            if line.startswith('cpu%d ' % cpu):
                return int(line.split()[8])
    return -1


#: Wake-ups between two readings of the steal counter when nothing stalls.
STEAL_EVERY = 100
#: Stalls kept per CPU (the rest only counted).
MAX_KEPT = 2000


def _probe(cpu, seconds, period, conn):
    # Forked from the benchmark: no collection of its heap here, which
    # would show as a stall of this CPU only.
    gc.disable()
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
        sched = 'SCHED_FIFO 99'
    except (PermissionError, OSError):
        sched = 'normal'
    period_ns = int(period * 1e9)
    now = time.monotonic_ns()
    end = now + int(seconds * 1e9)
    target = now + period_ns
    count = 0
    over = [0] * len(BINS)
    worst = 0
    stalls = []
    dropped = 0
    steal = _steal(cpu)
    while target < end:
        wait = target - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait * 1e-9)
        woke = time.monotonic_ns()
        late = woke - target
        count += 1
        worst = max(worst, late)
        for i, b in enumerate(BINS):
            if late > b * 1e9:
                over[i] += 1
        if late > KEEP * 1e9:
            s = _steal(cpu)
            if len(stalls) < MAX_KEPT:
                stalls.append(dict(t=woke * 1e-9, cpu=cpu,
                                   late_ms=late * 1e-6, steal_ticks=s - steal))
            else:
                dropped += 1
            steal = s
        elif count % STEAL_EVERY == 0:
            steal = _steal(cpu)
        # The next instant on the grid after now: a stall skips wake-ups.
        target += period_ns * max(1, (woke - target) // period_ns + 1)
    conn.send(dict(cpu=cpu, scheduler=sched, wakeups=count,
                   max_ms=worst * 1e-6, stalls_not_kept=dropped,
                   over_ms={'%g' % (b * 1e3): n for b, n in zip(BINS, over)},
                   stalls=stalls))
    conn.close()


class StallProbe:
    """Run the probe on every CPU in the background; collect on ``join``."""

    def __init__(self, seconds, period=1e-3, cpus=None):
        self.cpus = sorted(cpus if cpus is not None
                           else os.sched_getaffinity(0))
        self._procs = []
        for cpu in self.cpus:
            rx, tx = multiprocessing.Pipe(duplex=False)
            p = multiprocessing.Process(target=_probe,
                                        args=(cpu, seconds, period, tx),
                                        daemon=True)
            self._procs.append((p, rx))

    def start(self):
        """Start the probes."""
        for p, _ in self._procs:
            p.start()
        return self

    def join(self, timeout=30.0):
        """Return ``{cpu: result}`` once every probe has ended."""
        out = {}
        for p, rx in self._procs:
            if rx.poll(timeout):
                r = rx.recv()
                out[r['cpu']] = r
            p.join(1.0)
        return out

    def stop(self):
        """End the probes now (a benchmark that failed midway)."""
        for p, _ in self._procs:
            if p.is_alive():
                p.terminate()
                p.join(1.0)


def near(events, stalls, before=1.5, min_ms=0.0):
    """
    Return how many ``events`` [s] follow a stall within ``before`` s.

    A node's diagnostics report at 1 Hz: a miss reported at ``t``
    happened in the second before it (``before`` adds the delivery).  A
    stall's instant is its wake-up, the end of the stall.
    """
    times = [s['t'] for s in stalls if s['late_ms'] >= min_ms]
    return sum(1 for t in events
               if any(t - before <= s <= t for s in times))


def main(argv=None):
    """Probe every CPU for ``--seconds``; print a summary or JSON."""
    p = argparse.ArgumentParser(prog='stall_probe')
    p.add_argument('--seconds', type=float, default=60.0)
    p.add_argument('--period-ms', type=float, default=1.0)
    p.add_argument('--json', action='store_true')
    args = p.parse_args(argv)
    res = StallProbe(args.seconds, args.period_ms * 1e-3).start().join(
        args.seconds + 30.0)
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    for cpu, r in sorted(res.items()):
        print('cpu %d (%s): %d wake-ups, max %.3f ms, later than '
              '%s' % (cpu, r['scheduler'], r['wakeups'], r['max_ms'],
                      ', '.join('%s ms: %d' % kv
                                for kv in r['over_ms'].items())))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
