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
The whole loop in real time, as processes: misses, lateness, CPU, memory.

Each configuration runs the five nodes as ``ros2 run`` processes on the
wall clock (trajectory on its phase-locked timer, the plant in real time,
feedback without waiting) for ``--seconds``, after the graph has matched
and every node was reset.  Per node it reports what the node itself
publishes on ``/diagnostics``: samples and missed over the run, and the
lateness over the whole run from every report's window (the last 1000
samples): the median window p50, the largest window p99 (an upper bound
of the run's p99, since the windows cover the run) and the largest
lateness; the last window's p99 beside them.  And what the kernel
says of the process (CPU % over the run, RSS at the end).  Lateness is
against the k Ts grid for timer-driven nodes and the response time for
event-driven ones (docs/interfaces.md, "Diagnostics").  The tracking RMS
of the logger's run is printed beside the lockstep (offline) value for the
same move.  After each configuration the rclpy floor runs for up to 60 s
(bench/rclpy_floor.py: two processes exchanging only y[k] and u[k] at the
same rate): ``cpu_percent_total`` of the five nodes, ``floor_cpu_percent``
and their ratio ``cpu_over_floor``.

    python bench/bench_realtime.py [--seconds 60] [--json [PATH]]
        [--config 1x5ms 6x5ms 1x1ms] [--stress 20] [--priority 50] [--probe]

``--stress S`` runs two bounded busy processes (one per core) for S
seconds in the middle of each run.  The loop's nodes run under
``SCHED_FIFO``, as a robot computer runs its control loop, at
``bringup.PRIORITIES`` (plant 80, feedback 75, feedforward 72, trajectory
70; the logger normal); ``--priority P`` gives all four P instead, 0 the
normal scheduler.  ``--json`` records the result in
bench/results/realtime-<seconds>s[-normal][-probe][-stress].json
(realtime-1ms[...] for ``--config 1x1ms`` alone; ``-`` prints the JSON
instead of the table).
"""

import argparse
import collections
import dataclasses
import json
import math
import multiprocessing
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import json_option, machine, report, result_path  # noqa: E402
from common import rss_mb  # noqa: E402
from stall_probe import near, StallProbe  # noqa: E402
import rclpy_floor  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
import numpy as np  # noqa: E402
from ff_snap_ros import bringup  # noqa: E402
from ff_snap_ros.core import experiment, loop  # noqa: E402
from ff_snap_ros.core.deadlines import DeadlineMonitor  # noqa: E402

CONFIGS = {'1x5ms': (1, 5e-3), '6x5ms': (6, 5e-3), '1x1ms': (1, 1e-3)}
#: Samples in a node's diagnostics window.
WINDOW = DeadlineMonitor(1.0).window
FIELDS = ('samples', 'missed', 'lateness_p50_ms', 'lateness_p99_ms',
          'lateness_max_total_ms', 'late_over_warn', 'warn_ms')


def _busy(seconds):
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x += 1


def _proc_cpu_s(pid):
    with open('/proc/%d/stat' % pid) as f:
        parts = f.read().rsplit(')', 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf('SC_CLK_TCK')


def _steal_ticks():
    """Return (steal, total) CPU ticks of the machine (/proc/stat)."""
    with open('/proc/stat') as f:
        v = [int(x) for x in f.readline().split()[1:9]]
    return v[7], sum(v)


def setup_for(joints, ts, seconds, delay=0.0):
    """Return the paper's move, repeated to fill the run, at this Ts."""
    substeps = max(1, round(ts / 250e-6))
    base = experiment.paper_setup(n_joints=joints, ts=ts,
                                  substeps=substeps)
    repeat = int(math.ceil(seconds / (base.samples * ts))) + 1
    return experiment.paper_setup(
        n_joints=joints, ts=ts, substeps=substeps,
        move=dict(repeat=repeat), samples=int(seconds / ts),
        actuation_delay=delay)


def run_config(name, seconds, stress, domain_id, priority=0, probe=False,
               method='mr', delay=None,
               actuation='synchronous'):
    """
    Run one configuration; return the per-node results.

    ``priority``: the loop nodes' ``thread_priority``, one int for all or
    ``{exe: priority}``.  ``probe``: run :class:`stall_probe.StallProbe`
    beside the loop and set each report of new misses beside the moments
    the CPU was gone.  ``actuation``: 'synchronous' (u[k] acts at k Ts +
    ``delay``, the feedforward compensated for it) or 'on_arrival' (each
    command acts when it arrives, no compensation).
    """
    joints, ts = CONFIGS[name]
    if delay is None:
        delay = experiment.realtime_delay(ts)
    setup = setup_for(joints, ts, seconds,
                      delay if actuation == 'synchronous' else 0.0)
    out = tempfile.mkdtemp(prefix='bench_rt_')
    cfgs = bringup.node_configs(setup, method, output_dir=out,
                                realtime=True, thread_priority=priority,
                                actuation=actuation)
    b = bringup.Bringup(cfgs, processes=True, domain_id=domain_id,
                        workdir=os.path.join(out, 'w'))
    last = {}
    # Every report's window (the last WINDOW samples) from the moment the
    # windows hold only samples of the measured run: together they cover
    # it, so the largest window p99 bounds the run's p99 from above, and
    # the largest window max is the run's max.
    windows = collections.defaultdict(list)
    collect_from = [math.inf]
    # When each node reported new misses (monotonic s, how many), from
    # the baseline on, as the totals count them.
    miss_reports = collections.defaultdict(list)
    misses_from = [math.inf]

    def on_report(msg):
        now = time.monotonic()
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            before = last.get(st.hardware_id)
            last[st.hardware_id] = values
            if before is not None and now >= misses_from[0]:
                added = int(float(values.get('missed', 0))) - int(
                    float(before.get('missed', 0)))
                if added > 0:
                    miss_reports[st.hardware_id].append((now, added))
            if now >= collect_from[0] and float(values.get('window', 0)):
                windows[st.hardware_id].append(tuple(
                    float(values.get(k, 'nan')) for k in (
                        'lateness_p50_ms', 'lateness_p99_ms',
                        'lateness_max_ms')))
    with b:
        b.watcher.create_subscription(DiagnosticArray, '/diagnostics',
                                      on_report, 10)
        b.wait_for_graph(60)
        # Matching hands each late reader the transient-local history of
        # the writers (up to 1000 samples of reference and u_ff, refused
        # as old): let that start-up flood drain before the measured run.
        # It once kept feedback busy into the run: 130 stale measurements.
        b.spin_until(lambda: False, 3.0)
        # The plant last: its new epoch restarts the loop from one instant.
        # Reset first, it ran from its initial state on the
        # other nodes' stale state until their resets came in.
        b.reset(timeout=60.0)
        # The counters are totals since each node started: take the ones
        # of the first report after the reset as the baseline.
        last.clear()
        b.spin_until(lambda: len(last) >= len(b.procs), 5.0)
        base = {n: dict(d) for n, d in last.items()}
        pids = {n: p.pid for n, (p, _) in b.procs.items()}
        cpu0 = {n: _proc_cpu_s(pid) for n, pid in pids.items()}
        steal0 = _steal_ticks()
        t0 = time.monotonic()
        collect_from[0] = t0 + WINDOW * ts
        misses_from[0] = t0
        # To the last report: misses are reported up to 1.5 s after it.
        probes = StallProbe(seconds + 2.0).start() if probe else None
        try:
            workers = []
            if stress:
                b.spin_until(lambda: False,
                             max(0.0, (seconds - stress) / 2))
                workers = [multiprocessing.Process(target=_busy,
                                                   args=(stress,))
                           for _ in range(os.cpu_count() or 2)]
                for w in workers:
                    w.start()
            b.spin_until(lambda: False, seconds - (time.monotonic() - t0))
            for w in workers:
                w.join()
            wall = time.monotonic() - t0
            steal1 = _steal_ticks()
            b.spin_until(lambda: False, 1.5)  # one more diagnostics report
            cpu = {n: 100.0 * (_proc_cpu_s(pid) - cpu0[n]) / wall
                   for n, pid in pids.items()}
            rss = {n: rss_mb(pid) for n, pid in pids.items()}
            probed = probes.join() if probes is not None else None
        finally:
            # A run that failed midway leaves no SCHED_FIFO 99 probe on.
            if probes is not None:
                probes.stop()
    nodes = {}
    for n in pids:
        d = last.get('/' + n, {})
        d0 = base.get('/' + n, {})
        row = {k: float(d.get(k, 'nan')) for k in FIELDS}
        for k in ('samples', 'missed', 'late_over_warn'):
            row[k] = int(float(d.get(k, 0))) - int(float(d0.get(k, 0)))
        # Exact over the run: its p99 is within warn (Ts/5) exactly when
        # at most 1 % of its samples are later than that.
        row['late_over_warn_percent'] = 100.0 * row['late_over_warn'] / max(
            1, row['samples'])
        row.pop('lateness_max_total_ms')   # includes the start-up
        row['lateness_p99_last_window_ms'] = row['lateness_p99_ms']
        row['lateness_max_ms'] = math.nan
        w = np.array(windows.get('/' + n, []), dtype=float).reshape(-1, 3)
        if len(w):
            # Over the whole run (see on_report): the median window p50,
            # the largest window p99 (an upper bound), the largest max.
            row['lateness_p50_ms'] = float(np.median(w[:, 0]))
            row['lateness_p99_ms'] = float(np.max(w[:, 1]))
            row['lateness_max_ms'] = float(np.max(w[:, 2]))
        row['windows'] = len(w)
        row['cpu_percent'] = cpu[n]
        row['rss_mb'] = rss[n]
        extra = {k: v for k, v in d.items() if k.startswith(
            ('late_', 'dropped', 'measurement_gaps', 'samples_missed',
             'periods_without_input', 'late_inputs', 'input_phase',
             'gc_', 'scheduler', 'stale', 'commands_', 'min_slack',
             'max_lateness'))}
        row['counters'] = extra
        row['miss_reports'] = [(round(t - t0, 3), k)
                               for t, k in miss_reports.get('/' + n, [])]
        nodes[n] = row
    result = {'joints': joints, 'ts_ms': ts * 1e3, 'seconds': seconds,
              'stress_s': stress, 'thread_priority': priority,
              # CPU time the hypervisor gave other guests: on a virtual
              # machine, time no priority can win back.
              'steal_percent': 100.0 * (steal1[0] - steal0[0])
              / max(1, steal1[1] - steal0[1]),
              'nodes': nodes,
              'cpu_percent_total': sum(r['cpu_percent']
                                       for r in nodes.values())}
    if probed is not None:
        stalls = sorted((s for r in probed.values() for s in r['stalls']),
                        key=lambda s: s['t'])
        result['probe'] = {
            'per_cpu': {cpu: {k: v for k, v in r.items() if k != 'stalls'}
                        for cpu, r in probed.items()},
            'stalls': [dict(s, t=round(s['t'] - t0, 4)) for s in stalls],
            # Reports of new misses that came within 1.5 s after the probe
            # found a CPU gone for at least half a period.
            'miss_reports_after_stall': {
                n: near([t for t, _ in miss_reports.get('/' + n, [])],
                        stalls, min_ms=0.5 * ts * 1e3)
                for n in pids},
            'miss_reports': {n: len(miss_reports.get('/' + n, []))
                             for n in pids}}
    # The run after the reset is the newest (mr was the start-up, mr-1 the
    # moment between the logger's reset and the plant's).
    runs = sorted((f for f in os.listdir(out) if f.startswith(method)
                   and f.endswith('.json')),
                  key=lambda f: os.path.getmtime(os.path.join(out, f)))
    try:
        with open(os.path.join(out, runs[-1])) as f:
            logged = json.load(f)
        result['tracking_rms_realtime'] = logged['all']['rms']
        result['logged_samples'] = logged['samples']
    except (IndexError, OSError, KeyError, ValueError):
        result['tracking_rms_realtime'] = math.nan
    result.update(tracking(setup, method, nodes))
    return result


def tracking(setup, method, nodes):
    """Return the lockstep references of a real-time run, and its delays."""
    out = {'method': method, 'actuation_delay_ms': setup.actuation_delay
           * 1e3}
    # The same reference and run length offline: with D = 0 (the paper's
    # loop) and with the run's own D (what the run must equal when no
    # command is late).
    res = loop.run_method(dataclasses.replace(setup, actuation_delay=0.0),
                          method)
    out['tracking_rms_lockstep'] = res.summary()['all']['rms']
    out['tracking_rms_lockstep_same_delay'] = loop.run_method(
        setup, method).summary()['all']['rms']
    plant = nodes.get('plant_simulator_node', {}).get('counters', {})
    on_time = int(float(plant.get('commands_on_time', 0)))
    late = int(float(plant.get('commands_late', 0)))
    out['late_commands'] = late
    out['late_commands_percent'] = 100.0 * late / max(1, on_time + late)
    out['command_slack_min_ms'] = float(plant.get('min_slack_ns', -1)) / 1e6
    out['command_lateness_max_ms'] = float(plant.get('max_lateness_ns',
                                                     0)) / 1e6
    # When in its period each command arrived (act on arrival: when it
    # acts; synchronous: how much of D it used).
    out['input_phase_p50_ms'] = float(plant.get('input_phase_p50_ms',
                                                'nan'))
    out['input_phase_p99_ms'] = float(plant.get('input_phase_p99_ms',
                                                'nan'))
    return out


def table(results):
    """Return the results as a text table."""
    lines = ['%-7s %-22s %8s %7s %9s %9s %9s %8s %6s %7s' % (
        'config', 'node', 'samples', 'missed', 'p50 [ms]', 'p99 [ms]',
        'max [ms]', '>Ts/5 %', 'cpu %', 'RSS MB')]
    for name, res in results.items():
        if 'error' in res:
            lines.append('%-7s failed: %s' % (name, res['error'][:300]))
            continue
        for n, r in res['nodes'].items():
            lines.append('%-7s %-22s %8d %7d %9.3f %9.3f %9.3f %8.3f %6.1f '
                         '%7.1f' % (name, n, r['samples'], r['missed'],
                                    r['lateness_p50_ms'],
                                    r['lateness_p99_ms'],
                                    r['lateness_max_ms'],
                                    r['late_over_warn_percent'],
                                    r['cpu_percent'], r['rss_mb']))
        if 'floor_cpu_percent' in res:
            lines.append('%-7s all five nodes %.1f %% of a core; the rclpy '
                         'floor (y and u between two processes) %.1f %%: '
                         '%.2fx' % (name, res['cpu_percent_total'],
                                    res['floor_cpu_percent'],
                                    res['cpu_over_floor']))
        for m, r in [(res['method'], res)] + sorted(
                res.get('other_methods', {}).items()):
            lines.append(
                '%-7s %-4s tracking RMS e(t): real time %.3e, lockstep '
                '%.3e (D = 0), %.3e (D = %.3g ms); late commands %d (%.3f '
                '%%), commands arrive %.3f / %.3f ms after k Ts (p50 / p99)'
                % (name, m, r['tracking_rms_realtime'],
                   r['tracking_rms_lockstep'],
                   r['tracking_rms_lockstep_same_delay'],
                   r['actuation_delay_ms'], r['late_commands'],
                   r['late_commands_percent'], r['input_phase_p50_ms'],
                   r['input_phase_p99_ms']))
        pr = res.get('probe')
        if pr:
            for cpu, r in sorted(pr['per_cpu'].items()):
                lines.append('%-7s probe cpu %s: max wake-up lateness %.3f '
                             'ms; later than %s' % (
                                 name, cpu, r['max_ms'], ', '.join(
                                     '%s ms: %d' % kv
                                     for kv in r['over_ms'].items())))
            lines.append('%-7s reports of new misses after a stall of the '
                         'CPU >= Ts/2 (1.5 s before): %s' % (name, ', '.join(
                             '%s %d of %d' % (n, pr['miss_reports_after_stall']
                                              [n], pr['miss_reports'][n])
                             for n in pr['miss_reports'])))
    return '\n'.join(lines)


def main(argv=None):
    """Run the configurations; print a table or JSON."""
    p = argparse.ArgumentParser(prog='bench_realtime')
    p.add_argument('--seconds', type=float, default=60.0)
    p.add_argument('--config', nargs='+', default=list(CONFIGS),
                   choices=list(CONFIGS))
    p.add_argument('--stress', type=float, default=0.0,
                   help='seconds of two busy processes mid-run')
    p.add_argument('--domain-id', type=int, default=77)
    p.add_argument('--priority', type=int, default=None,
                   help="one SCHED_FIFO priority for the loop's nodes (0: "
                   'the normal scheduler); default: bringup.PRIORITIES')
    p.add_argument('--probe', action='store_true',
                   help='run a SCHED_FIFO 99 wake-up probe per CPU beside '
                   'the loop (bench/stall_probe.py)')
    p.add_argument('--methods', nargs='+', default=['mr', 'bd'],
                   help='the first is the run reported per node; the '
                   'others run after it, each its own loop, for their '
                   'tracking (tracking_rms_realtime_<method>)')
    p.add_argument('--actuation', default='synchronous',
                   choices=['synchronous', 'on_arrival'])
    p.add_argument('--delay', type=float, default=None,
                   help='the actuation delay D [s] (synchronous; default '
                   'experiment.realtime_delay(ts), one period)')
    json_option(p, None, 'bench/results/realtime-<configuration>.json')
    args = p.parse_args(argv)
    if args.json == '':
        args.json = result_path(result_name(args))
    results = {}
    for c in args.config:
        try:
            runs = {m: run_config(c, args.seconds, args.stress,
                                  args.domain_id,
                                  bringup.PRIORITIES if args.priority
                                  is None else args.priority,
                                  probe=args.probe, method=m,
                                  delay=args.delay,
                                  actuation=args.actuation)
                    for m in args.methods}
        except (TimeoutError, RuntimeError) as exc:
            # A configuration the machine cannot run is a result too.
            results[c] = {'error': str(exc)[:2000], 'nodes': {}}
        else:
            first = runs.pop(args.methods[0])
            first['other_methods'] = runs
            # The rclpy floor, in the same run: y and u alone.
            first.update(rclpy_floor.measure(
                CONFIGS[c][1], min(args.seconds, 60.0), args.domain_id + 1,
                CONFIGS[c][0]))
            first['cpu_over_floor'] = first['cpu_percent_total'] / \
                first['floor_cpu_percent']
            for m, r in runs.items():
                first['tracking_rms_realtime_' + m] = \
                    r['tracking_rms_realtime']
            results[c] = first
        print('%s done: %s' % (c, json.dumps(results[c])[:200]),
              file=sys.stderr)
    report(args.json, {'machine': machine(), 'results': results},
           lambda res: print(res['machine'] + '\n' + table(res['results'])))
    return 0


def result_name(args):
    """Name the result file after the run's configuration."""
    name = 'realtime-' + ('1ms' if args.config == ['1x1ms']
                          else '%gs' % args.seconds)
    for flag, on in (('normal', args.priority == 0), ('probe', args.probe),
                     ('stress', args.stress),
                     ('on-arrival', args.actuation == 'on_arrival')):
        name += '-' + flag if on else ''
    return name


if __name__ == '__main__':
    raise SystemExit(main())
