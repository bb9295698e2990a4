#!/usr/bin/env python3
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
Two hosts on one machine: the loop across a veth link between namespaces.

:class:`Link` creates two network namespaces, ``host`` and ``robot``,
joined by a veth pair (10.213.0.1/30 on the host side, 10.213.0.2/30 on
the robot side; each namespace has only its loopback and its end of the
veth, so these addresses exist nowhere else).  :func:`run_across` runs the
loop as processes with plant_simulator_node, the "robot", alone in
``robot`` and the other nodes, the bringup's own watcher included, in
``host``: a driver process started in ``host`` runs
:class:`ff_snap_ros.bringup.Bringup` with the prefix ``ip netns exec
<robot>`` for the plant.  DDS between the two therefore crosses the veth:

* Fast DDS's shared-memory transport is off
  (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, honoured by Fast DDS 2.14: no
  ``/dev/shm/fastrtps_*`` segment is created or mapped), so the plant
  cannot reach the other nodes through ``/dev/shm`` either;
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``: multicast discovery on the veth
  (it works on a veth with no route added, once the veth is RUNNING:
  :meth:`Link.up` waits for that);
* ``FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_lossy_link.xml`` (by
  default; ``profile=None`` for Fast DDS's own timing): heartbeats every
  10 ms instead of 3 s, so that a lost packet is repaired within about a
  period instead of stalling the lockstep loop for seconds.

:meth:`Link.loss` drops a given percentage of the packets in both
directions with an nftables rule on the robot's end of the veth
(``numgen random mod 100 < N drop``, counted).

Needs root (CI runs as root).  Command line (with the install sourced)::

    python3 tools/twohosts.py [--loss 0 5 20] [--samples 0]
        [--realtime SECONDS] [--default-dds] [--json]

runs the paper's lockstep loop (mr) across the link at each loss rate and
prints wall time, the largest difference from the offline loop, traffic
on the veth and dropped packets; ``bench/bench_twohosts.py`` repeats that
for docs/reliability.md.
"""

import argparse
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

HOST_ADDR = '10.213.0.1/30'
ROBOT_ADDR = '10.213.0.2/30'
PLANT = 'plant_simulator_node'
#: The DDS settings of every process of the loop across the link.
DDS_ENV = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
           'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
#: Variables that would change discovery or transports behind our back.
DDS_UNSET = ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS',
             'FASTRTPS_DEFAULT_PROFILES_FILE', 'RMW_FASTRTPS_USE_QOS_FROM_XML',
             'ROS_DISCOVERY_SERVER')
#: The Fast DDS profile for a lossy link (config/fastdds_lossy_link.xml).
PROFILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(
    __file__))), 'config', 'fastdds_lossy_link.xml')
NFT_TABLE = 'ff_snap_loss'
#: Polls SIOCGIFFLAGS until IFF_RUNNING (argv: device, timeout [s]); sysfs
#: and ``ip link`` do not show that flag.
_WAIT_RUNNING = '''
import fcntl, socket, struct, sys, time
dev, end = sys.argv[1].encode(), time.monotonic() + float(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
while not struct.unpack('16sH', fcntl.ioctl(
        s.fileno(), 0x8913, struct.pack('16sH', dev, 0)))[1] & 0x40:
    if time.monotonic() > end:
        sys.exit(1)
    time.sleep(0.02)
'''
_NAME = re.compile(r'^ffs-(\d+)-(\d+)-(host|robot)$')
_counter = [0]


class LinkError(RuntimeError):
    """The machine does not allow the link (the reason says why)."""


def _run(cmd, check=True, **kw):
    """Run a command; raise with its output if it fails."""
    res = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if check and res.returncode != 0:
        raise LinkError('%s failed (%d): %s' % (' '.join(cmd), res.returncode,
                                                (res.stderr
                                                 or res.stdout).strip()))
    return res


def unsupported():
    """Return why network namespaces cannot be made here, or None."""
    if os.geteuid() != 0:
        return 'network namespaces need root (CI runs as root)'
    if shutil.which('ip') is None:
        return 'no ip command (iproute2)'
    probe = 'ffs-%d-probe' % os.getpid()
    res = _run(['ip', 'netns', 'add', probe], check=False)
    if res.returncode != 0:
        return 'ip netns add is not allowed here: %s' % res.stderr.strip()
    _run(['ip', 'netns', 'del', probe], check=False)
    return None


def ensure_nft():
    """Return None when nft is usable, installing nftables if missing."""
    if shutil.which('nft') is None:
        if os.geteuid() != 0 or shutil.which('apt-get') is None:
            return 'no nft, and no root apt-get to install nftables'
        env = dict(os.environ, DEBIAN_FRONTEND='noninteractive')
        cmd = ['apt-get', 'install', '-y', '-q', 'nftables']
        if _run(cmd, check=False, env=env).returncode != 0:
            _run(['apt-get', 'update', '-q'], check=False, env=env)
            res = _run(cmd, check=False, env=env)
            if res.returncode != 0:
                return 'apt-get install nftables failed: %s' % (
                    res.stderr.strip()[-500:])
    if shutil.which('nft') is None:
        return 'nftables installed, but no nft command'
    return None


def remove_stale():
    """Delete the namespaces of earlier runs whose process is gone."""
    res = _run(['ip', 'netns', 'list'], check=False)
    for line in res.stdout.splitlines():
        m = _NAME.match(line.split()[0]) if line.strip() else None
        if m and not os.path.exists('/proc/%s' % m.group(1)):
            _run(['ip', 'netns', 'del', m.group(0)], check=False)


class Link:
    """
    Two network namespaces joined by a veth pair; a context manager.

    Names are unique per process and link (``ffs-<pid>-<n>-host`` and
    ``-robot``; veth ``ff<pid>h<n>`` and ``ff<pid>r<n>``).  Leaving the
    context (even on an exception) deletes both namespaces, and with
    them the veth and any nftables rule.  ``Link(**link.names())``
    attaches to an existing link (the driver process does).
    """

    def __init__(self, host=None, robot=None, host_veth=None,
                 robot_veth=None):
        if host is None:
            n = _counter[0]
            _counter[0] += 1
            pid = os.getpid()
            host, robot = ('ffs-%d-%d-%s' % (pid, n, side)
                           for side in ('host', 'robot'))
            host_veth, robot_veth = ('ff%d%s%d' % (pid, side, n)
                                     for side in 'hr')
            self._owner = True
        else:
            self._owner = False
        self.ns = {'host': host, 'robot': robot}
        self.veth = {'host': host_veth, 'robot': robot_veth}

    def names(self):
        """Return the keyword arguments that attach to this link."""
        return dict(host=self.ns['host'], robot=self.ns['robot'],
                    host_veth=self.veth['host'],
                    robot_veth=self.veth['robot'])

    def up(self):
        """Create the namespaces and the veth, address and raise them."""
        remove_stale()
        h, r = self.ns['host'], self.ns['robot']
        hv, rv = self.veth['host'], self.veth['robot']
        try:
            _run(['ip', 'netns', 'add', h])
            _run(['ip', 'netns', 'add', r])
            _run(['ip', 'link', 'add', hv, 'netns', h, 'type', 'veth',
                  'peer', 'name', rv, 'netns', r])
            for side, addr in (('host', HOST_ADDR), ('robot', ROBOT_ADDR)):
                ns, dev = self.ns[side], self.veth[side]
                _run(['ip', '-n', ns, 'addr', 'add', addr, 'dev', dev])
                _run(['ip', '-n', ns, 'link', 'set', dev, 'up', 'multicast',
                      'on'])
                _run(['ip', '-n', ns, 'link', 'set', 'lo', 'up'])
            self._wait_running()
        except BaseException:
            self.down()
            raise
        return self

    def _wait_running(self, timeout=10.0):
        """
        Wait until both veth ends are RUNNING (carrier seen).

        The end raised last becomes RUNNING only about a second after
        ``ip link set up`` (the kernel's link watch), and Fast DDS leaves
        out an interface that is not RUNNING when a participant is
        created: such a participant only ever talks on its loopback and
        never discovers the other side (seen: a participant started at
        once in the robot namespace sent nothing on the veth, 5 times in 5,
        and after this wait 5 in 5 discovered).
        """
        for side in ('host', 'robot'):
            res = _run(self.prefix(side) + [
                sys.executable, '-c', _WAIT_RUNNING, self.veth[side],
                str(timeout)], check=False)
            if res.returncode != 0:
                raise LinkError('%s not RUNNING after %.0f s: %s'
                                % (self.veth[side], timeout,
                                   res.stderr.strip()[-300:]))

    def down(self):
        """Delete both namespaces (the veth and nft rules go with them)."""
        for ns in self.ns.values():
            _run(['ip', 'netns', 'del', ns], check=False)

    def __enter__(self):
        """Bring the link up."""
        return self.up()

    def __exit__(self, *exc):
        """Tear the link down."""
        if self._owner:
            self.down()

    def exists(self):
        """Return whether both namespaces exist."""
        names = [line.split()[0] for line in _run(
            ['ip', 'netns', 'list']).stdout.splitlines() if line.strip()]
        return all(ns in names for ns in self.ns.values())

    def prefix(self, side):
        """Return the command prefix that runs a command on ``side``."""
        return ['ip', 'netns', 'exec', self.ns[side]]

    def stats(self, side, dev=None):
        """Return the byte and packet counters of a device of ``side``."""
        out = _run(['ip', '-j', '-s', '-n', self.ns[side], 'link', 'show',
                    'dev', dev or self.veth[side]]).stdout
        st = json.loads(out)[0]['stats64']
        return {'rx_bytes': st['rx']['bytes'],
                'tx_bytes': st['tx']['bytes'],
                'rx_packets': st['rx']['packets'],
                'tx_packets': st['tx']['packets']}

    def loss(self, percent):
        """
        Drop ``percent`` % of the packets both ways at the robot's veth.

        An nftables table in the robot's namespace, one counted rule in the
        input and one in the output hook; 0 removes it.
        """
        percent = int(percent)
        if not 0 <= percent <= 100:
            raise ValueError('loss must be 0 ... 100 %%, got %r' % percent)
        nft = self.prefix('robot') + ['nft']
        _run(nft + ['delete', 'table', 'inet', NFT_TABLE], check=False)
        if percent == 0:
            return
        dev = self.veth['robot']
        _run(nft + ['add', 'table', 'inet', NFT_TABLE])
        for chain, hook, match in (('in', 'input', 'iifname'),
                                   ('out', 'output', 'oifname')):
            _run(nft + ['add chain inet %s %s { type filter hook %s '
                        'priority 0 ; policy accept ; }'
                        % (NFT_TABLE, chain, hook)])
            # First count every packet, then drop N % of them.
            _run(nft + ['add rule inet %s %s %s "%s" counter'
                        % (NFT_TABLE, chain, match, dev)])
            _run(nft + ['add rule inet %s %s %s "%s" numgen random mod 100 '
                        '< %d counter drop' % (NFT_TABLE, chain, match, dev,
                                               percent)])

    def counters(self):
        """
        Return what the loss rules saw and dropped, per direction.

        ``{'in': n, 'out': n, 'in_seen': n, 'out_seen': n}`` packets
        (into and out of the robot); all 0 without a loss rule.
        """
        res = _run(self.prefix('robot') + ['nft', '-j', 'list', 'table',
                                           'inet', NFT_TABLE], check=False)
        out = {'in': 0, 'out': 0, 'in_seen': 0, 'out_seen': 0}
        if res.returncode != 0:
            return out
        for item in json.loads(res.stdout)['nftables']:
            rule = item.get('rule')
            if not rule:
                continue
            drops = any('drop' in e for e in rule['expr'])
            for e in rule['expr']:
                if 'counter' in e:
                    key = rule['chain'] + ('' if drops else '_seen')
                    out[key] += e['counter']['packets']
        return out


def dds_env(profile=PROFILE, base=None):
    """
    Return the environment of the loop's processes across the link.

    ``base`` (default: os.environ) with :data:`DDS_UNSET` removed,
    :data:`DDS_ENV` set and ``FASTRTPS_DEFAULT_PROFILES_FILE=profile``
    (None: Fast DDS's default timing).
    """
    env = dict(os.environ if base is None else base)
    for key in DDS_UNSET:
        env.pop(key, None)
    env.update(DDS_ENV)
    if profile:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = os.path.abspath(profile)
    return env


def shm_mappings(pid):
    """Return the Fast DDS shared-memory files process ``pid`` maps."""
    try:
        with open('/proc/%d/maps' % pid) as f:
            return sorted({line.split()[-1] for line in f
                           if '/dev/shm/' in line and 'fastrtps' in line})
    except OSError:
        return []


def _delta(a, b):
    return {k: b[k] - a[k] for k in a}


# -- the driver: runs in the host namespace ------------------------------------


def make_setup(spec):
    """
    Return the experiment of a run: the paper's, maybe cut or repeated.

    ``samples`` (0: the whole move) cuts the run, ``repeat`` repeats the
    move; a real-time run of ``realtime`` seconds repeats it to fill them.
    """
    from ff_snap_ros.core import experiment
    kw = dict(n_joints=int(spec.get('joints', 1)))
    base = experiment.paper_setup(**kw)
    seconds = float(spec.get('realtime', 0.0))
    if seconds:
        kw['move'] = dict(repeat=int(math.ceil(
            seconds / (base.samples * base.ts))) + 1)
        kw['samples'] = int(round(seconds / base.ts))
    elif int(spec.get('repeat', 1)) != 1:
        kw['move'] = dict(repeat=int(spec['repeat']))
    if spec.get('samples'):
        kw['samples'] = int(spec['samples'])
    if seconds:
        # Real time: u[k] acts at k Ts + D, the feedforward compensated.
        kw['actuation_delay'] = experiment.realtime_delay(base.ts)
    return experiment.paper_setup(**kw)


def drive(spec):
    """
    Run the loop once, from the host namespace; return what was measured.

    ``spec`` (a dict) has the link's names (``link``), ``method``,
    ``joints``, ``samples`` (0: the whole move), ``repeat``, ``loss`` [%],
    ``realtime`` (seconds on the wall clock; 0: lockstep), ``out`` and
    ``domain_id``.  The loss applies from after discovery and the resets
    to the end of the run.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from ff_snap_ros import bringup
    from ff_snap_ros.wire import layouts as itf
    from ff_snap_ros.nodes.common import DATA_QOS
    from sensor_msgs.msg import JointState
    link = Link(**spec['link'])
    setup = make_setup(spec)
    realtime = float(spec.get('realtime', 0.0))
    out = spec['out']
    name = 'run'
    cfgs = bringup.node_configs(setup, spec.get('method', 'mr'),
                                output_dir=out, run_name=name,
                                realtime=bool(realtime))
    workdir = os.path.join(out, 'w')
    os.makedirs(workdir, exist_ok=True)
    b = bringup.Bringup(cfgs, processes=True, domain_id=spec['domain_id'],
                        workdir=workdir, prefix={PLANT: link.prefix('robot')})
    res = {'spec': spec, 'samples': setup.samples,
           'loss_percent': int(spec['loss'])}
    diag = {}
    arrivals = []           # (stamp, arrival) [ns] of each y[k] seen here
    with b:
        b.watcher.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: diag.update({s.hardware_id: {
                kv.key: kv.value for kv in s.values} for s in m.status}), 10)
        b.watcher.create_subscription(
            JointState, 'joint_states', lambda m: arrivals.append(
                (itf.stamp_ns(m.header.stamp), time.time_ns())), DATA_QOS)
        t0 = time.monotonic()
        b.wait_for_graph(timeout=90.0)
        if realtime:
            b.call('/%s/reset' % PLANT, timeout=30.0)
        b.reset()
        res['discovery_s'] = time.monotonic() - t0
        res['shm'] = {n: shm_mappings(p.pid) for n, (p, _) in b.procs.items()}
        res['shm']['(driver)'] = shm_mappings(os.getpid())
        link.loss(spec['loss'])
        if realtime:
            # The counters are totals since each node started: the first
            # report of every node after the loss is on is the baseline.
            diag.clear()
            b.spin_until(lambda: len(diag) >= len(b.procs), 10.0)
            res['diagnostics_base'] = {n: dict(d) for n, d in diag.items()}
        del arrivals[:]
        before = {s: link.stats(s) for s in ('host', 'robot')}
        lo0 = link.stats('robot', 'lo')
        t_start = time.time()
        if realtime:
            t1 = time.perf_counter()
            b.spin_until(lambda: False, realtime)
            res['wall_s'] = time.perf_counter() - t1
            b.spin_until(lambda: False, 1.5)   # one more diagnostics report
        else:
            res['wall_s'] = b.run(setup.samples, timeout=spec.get(
                'timeout', 900.0))
            b.wait_for_file(os.path.join(out, name + '.json'), t_start,
                            timeout=120.0)
        res['dropped'] = link.counters()
        link.loss(0)
        after = {s: link.stats(s) for s in ('host', 'robot')}
        res['veth'] = {s: _delta(before[s], after[s]) for s in before}
        d = res['dropped']
        res['loss_measured'] = {side: d[side] / max(d[side + '_seen'], 1)
                                for side in ('in', 'out')}
        res['robot_lo'] = _delta(lo0, link.stats('robot', 'lo'))
        res['robot_ns_pids'] = _pids_in(link.ns['robot'])
        res['plant_pid'] = b.procs[PLANT][0].pid
        res['diagnostics'] = diag
        procs = {n: p for n, (p, _) in b.procs.items()}
    res['returncodes'] = {n: p.returncode for n, p in procs.items()}
    if realtime:
        res['watcher'] = _arrival_figures(arrivals, int(round(
            setup.ts * 1e9)))
        res['counted'] = counted(res['diagnostics_base'], res['diagnostics'])
    res['summaries'] = {}
    for cfg in cfgs:
        path = os.path.join(workdir, cfg.name + '.log')
        with open(path, errors='replace') as f:
            lines = [ln for ln in f if '%s: ' % cfg.name in ln
                     and ' samples, ' in ln and ' missed' in ln]
        res['summaries'][cfg.name] = lines[-1].strip() if lines else ''
        if cfg.name == PLANT:
            with open(path, errors='replace') as f:
                rtt = re.findall(r'round trip (\d+) us', f.read())
            res['round_trip_median_us'] = int(rtt[-1]) if rtt else None
    record = os.path.join(out, name + ('.json' if realtime else '.npz'))
    res['record'] = record if os.path.exists(record) else None
    return res


#: The arrays of a run record compared with the offline loop.
COMPARED = ('y', 'u', 'u_ff', 'y_fine', 'e_fine')


def difference(a, b):
    """
    Return the largest difference of two runs, relative to the peak.

    ``a``, ``b``: run records
    (:func:`ff_snap_ros.recording.records.load_run`) or
    :class:`ff_snap_ros.core.loop.LoopResult`.  Returns ``(diff,
    missing)``: per array of :data:`COMPARED`, max |a - b| / max |b| over
    the entries ``a`` has, and the sample indices k where ``a`` has none
    (a record's NaN: the logger never received that value).
    """
    diff, missing = {}, {}
    for key in COMPARED:
        x = np.asarray(a[key] if isinstance(a, dict) else getattr(a, key))
        y = np.asarray(b[key] if isinstance(b, dict) else getattr(b, key))
        if x.shape != y.shape:
            diff[key] = math.inf
            continue
        gone = np.isnan(x) & ~np.isnan(y)
        per_sample = x.shape[-1] // max(len(np.asarray(
            a['k'] if isinstance(a, dict) else a.t)), 1)
        missing[key] = sorted({int(i) // max(per_sample, 1)
                               for i in np.nonzero(gone)[-1]})
        peak = max(float(np.max(np.abs(y))), 1e-300)
        diff[key] = float(np.max(np.abs(np.where(gone, y, x) - y))) / peak
    return diff, missing


def offline_difference(result):
    """
    Compare a lockstep run's record with the offline loop of its setup.

    Returns ``{'difference': ..., 'missing': ...}`` of :func:`difference`,
    the difference with ``summary``: the largest relative difference of
    every metric of e(t)
    (:func:`ff_snap_ros.apps.demo.max_relative_difference`).
    """
    from ff_snap_ros.apps import demo
    from ff_snap_ros.recording import records
    from ff_snap_ros.core import loop, metrics
    spec = result['spec']
    rec = records.load_run(result['record'])
    res = loop.run_method(make_setup(spec), spec['method'])
    diff, missing = difference(rec, res)
    ros = metrics.summarize(rec['t_fine'], rec['e_fine'],
                            int(rec['substeps']), rec['phase'])
    diff['summary'] = demo.max_relative_difference(ros, res.summary())
    return {'difference': diff, 'missing': missing}


def _arrival_figures(arrivals, ts_ns):
    """
    Sum up what an independent reader saw of y[k] in real time.

    ``late``: measurements that arrived more than one period after their
    stamp k Ts; ``gaps``: indices never received between the first and
    the last.
    """
    if not arrivals:
        return {'received': 0, 'late': 0, 'gaps': 0, 'delay_max_ms': 0.0}
    ks = sorted({stamp // ts_ns for stamp, _ in arrivals})
    delays = [arrival - stamp for stamp, arrival in arrivals]
    return {'received': len(arrivals),
            'late': sum(d > ts_ns for d in delays),
            'gaps': ks[-1] - ks[0] + 1 - len(ks),
            'delay_p50_ms': sorted(delays)[len(delays) // 2] * 1e-6,
            'delay_max_ms': max(delays) * 1e-6}


def counted(base, last):
    """
    Return what each node counted during a run: ``last`` minus ``base``.

    Per node (fully qualified name) the integer counters of its
    ``/diagnostics`` report (lateness figures and flags are left out).
    """
    out = {}
    for node, values in last.items():
        row = {}
        for key, value in values.items():
            try:
                now = int(value)
                then = int(base.get(node, {}).get(key, 0))
            except ValueError:
                continue
            if key not in ('window', 'next_sample', 'max_late_ns',
                           'max_input_phase_ns', 'missed_since_last_report'):
                row[key] = now - then
        out[node] = row
    return out


def _pids_in(ns):
    res = _run(['ip', 'netns', 'pids', ns], check=False)
    return sorted(int(p) for p in res.stdout.split())


def run_across(link, out, domain_id, loss=0, method='mr', joints=1,
               samples=0, repeat=1, realtime=0.0, profile=PROFILE,
               timeout=900.0):
    """
    Run the loop across ``link`` (a driver process in its host namespace).

    ``profile``: the Fast DDS XML profile of every process (None: Fast
    DDS's defaults); the other arguments are those of :func:`drive`.

    Returns the driver's result (:func:`drive`); raises RuntimeError with
    the driver's output if it fails.  The driver runs in its own process
    group, which is killed if it overruns ``timeout``.
    """
    os.makedirs(out, exist_ok=True)
    spec = dict(link=link.names(), out=os.path.abspath(out),
                domain_id=int(domain_id), loss=int(loss), method=method,
                joints=int(joints), samples=int(samples), repeat=int(repeat),
                realtime=float(realtime), timeout=float(timeout),
                profile=profile and os.path.abspath(profile))
    spec_path = os.path.join(out, 'spec.json')
    result_path = os.path.join(out, 'result.json')
    with open(spec_path, 'w') as f:
        json.dump(spec, f)
    cmd = link.prefix('host') + [sys.executable, os.path.abspath(__file__),
                                 'drive', spec_path, result_path]
    log_path = os.path.join(out, 'driver.log')
    with open(log_path, 'wb') as log:
        proc = subprocess.Popen(cmd, env=dds_env(profile), stdout=log,
                                stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout + 180.0)
        except subprocess.TimeoutExpired:
            rc = None
        finally:
            if proc.poll() is None or rc is None:
                _kill_group(proc)
    if rc != 0 or not os.path.exists(result_path):
        with open(log_path, errors='replace') as f:
            text = f.read()[-4000:]
        raise RuntimeError('driver failed (%s):\n%s' % (rc, text))
    with open(result_path) as f:
        return json.load(f)


def _kill_group(proc):
    """End the driver's process group: the driver and its node processes."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=20.0)
            return
        except subprocess.TimeoutExpired:
            continue


def _driver_main(spec_path, result_path):
    with open(spec_path) as f:
        spec = json.load(f)
    res = drive(spec)
    tmp = result_path + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(res, f, indent=1, default=float)
    os.replace(tmp, result_path)
    return 0


def describe(r):
    """Return one line about a run's result."""
    line = ('loss %3d %%: %d samples in %.2f s wall; veth (robot side) rx %d'
            ' B / tx %d B, robot lo %d B; dropped in %d / out %d packets'
            % (r['loss_percent'], r['samples'], r['wall_s'],
               r['veth']['robot']['rx_bytes'], r['veth']['robot']['tx_bytes'],
               r['robot_lo']['rx_bytes'] + r['robot_lo']['tx_bytes'],
               r['dropped']['in'], r['dropped']['out']))
    if 'offline' in r:
        line += '; vs offline %.1e' % max(r['offline']['difference'].values())
        gone = {k: v for k, v in r['offline']['missing'].items() if v}
        if gone:
            line += ' (not in the record: %s)' % gone
    if r['spec']['realtime']:
        plant = r['counted'].get('/' + PLANT, {})
        line += ('; plant inputs %s, late %s, periods without input %s, '
                 'missed %s; an independent reader of y: %s' % (
                     plant.get('inputs'), plant.get('late_inputs'),
                     plant.get('periods_without_input'), plant.get('missed'),
                     r['watcher']))
    return line


def main(argv=None):
    """Run the loop across a link at each loss rate; print the figures."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ['drive']:
        return _driver_main(*argv[1:3])
    p = argparse.ArgumentParser(prog='twohosts', description=(
        'The loop across a veth link between two network namespaces, the '
        'plant alone on the robot side.'))
    p.add_argument('--loss', type=int, nargs='+', default=[0, 5, 20],
                   help='packet loss [%%] of each run (default: %(default)s)')
    p.add_argument('--samples', type=int, default=0,
                   help='samples per run (0: the whole move)')
    p.add_argument('--realtime', type=float, default=0.0,
                   help='run in real time for this many seconds instead')
    p.add_argument('--default-dds', action='store_true',
                   help='Fast DDS default timing instead of %s'
                   % os.path.relpath(PROFILE))
    p.add_argument('--domain-id', type=int, default=42)
    p.add_argument('--json', action='store_true')
    args = p.parse_args(argv)
    reason = unsupported() or (ensure_nft() if any(args.loss) else None)
    if reason:
        print('twohosts: %s' % reason, file=sys.stderr)
        return 2
    results = []
    with Link() as link:
        for loss in args.loss:
            out = tempfile.mkdtemp(prefix='twohosts_')
            r = run_across(link, out, args.domain_id, loss=loss,
                           samples=args.samples, realtime=args.realtime,
                           profile=None if args.default_dds else PROFILE)
            if not args.realtime:
                r['offline'] = offline_difference(r)
            results.append(r)
            print(describe(r), file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(results, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
