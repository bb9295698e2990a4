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
A recorded run's bag back into the NPZ schema of :mod:`.records`.

:func:`bag_to_npz` (console script ``bag_to_npz``, :func:`main`) works in
bounded memory: rows are spooled to temporary files and the NPZ members
are written block by block.
"""

import argparse
import json
import math
import os
import sys
import tempfile
import zipfile

import numpy as np

from ff_snap_ros.recording.reader import read_bag_info, read_messages, recover

__all__ = ['bag_to_npz', 'main']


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
    from ff_snap_ros.wire import layouts as itf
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


#: The topics bag_to_npz reads, by role (a topic's last name component).
_ROLES = ('reference_fine', 'output_fine', 'joint_states',
          'feedforward_block', 'effort_command_block',
          'feedforward_stamped', 'effort_command_stamped')
#: Roles of the effort block layout: the NPZ key of each.
_BLOCKS = {'feedforward_block': 'u_ff', 'effort_command_block': 'u'}
#: Per-sample roles: the NPZ key and the JointState field of each.
_FIELDS = {'joint_states': ('y', 'position'),
           'feedforward_stamped': ('u_ff', 'effort'),
           'effort_command_stamped': ('u', 'effort')}


def bag_to_npz(bag, npz_path=None, block=4096, last=None):
    """
    Convert a recorded run into the NPZ schema of :mod:`.records`.

    The arrays are those :meth:`LoggerNode.arrays` builds from the same
    messages: periods with both ``reference_fine`` and ``output_fine``,
    relative to the first; ``y``, ``u``, ``u_ff`` from ``joint_states``,
    ``feedforward_block`` and ``effort_command_block`` (or the stamped
    ``feedforward_stamped``, ``effort_command_stamped``; nan where
    missing); ``e_fine = r_fine - y_fine``; ``phase`` classified over the
    whole run.  Topics are matched by their last name component.  Joints,
    Ts and N come from the bag's ``custom_data``
    (:func:`.bag.loop_custom_data`), else from the first fine-grid message.

    ``last``: the run's last sample index (the logger's): periods after it
    that are in the bag (a fine-grid message carries several periods, and
    the run may end inside one) are left out.

    Memory stays bounded: rows are spooled to temporary files and the NPZ
    members are written block by block.  A truncated bag is converted up
    to its last complete chunk.  Returns the NPZ path (default
    ``<bag>.npz`` beside the bag folder).
    """
    from ff_snap_ros.recording.records import atomic_write
    bag = os.path.abspath(os.fspath(bag))
    if npz_path is None:
        npz_path = bag.rstrip(os.sep) + '.npz'
    info = read_bag_info(bag)
    with tempfile.TemporaryDirectory(prefix='bag_to_npz-') as tmp:
        rows, grid, rejected = _spool(bag, info, tmp)
        run = _Aligned(bag, rows, grid, last, block)
        atomic_write(npz_path, run.write)
    if rejected:
        print('bag_to_npz: %d messages did not follow their layout and were'
              ' skipped' % rejected, file=sys.stderr)
    return npz_path


def _custom_grid(custom):
    """Return joints, Ts [ns] and N of a bag's ``custom_data`` (or None)."""
    joints = json.loads(custom['ff_snap_ros.joints']) \
        if 'ff_snap_ros.joints' in custom else None
    ts_ns = int(custom.get('ff_snap_ros.ts_ns', 0)) or None
    n = int(custom.get('ff_snap_ros.substeps', 0)) or None
    return joints, ts_ns, n


def _spool(bag, info, folder):
    """
    Read the bag's messages into rows spooled under ``folder``.

    Returns the rows (NPZ key -> :class:`_Rows`), the grid (joints, Ts
    [ns], N; from the ``custom_data``, else from the first fine-grid
    message) and the number of messages that did not follow their layout.
    """
    from ff_snap_ros.wire import layouts as itf
    joints, ts_ns, n = _custom_grid(info['custom_data'])
    topics = [t for t in info['topics'] if _role(t) in _ROLES]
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
        try:
            k, key, vs, shape = _unpack_rows(role, msg, joints, ts_ns, n)
        except (itf.InterfaceError, ValueError):
            rejected += 1
            continue
        if key not in rows:
            rows[key] = _Rows(folder, key, shape)
        for i, v in enumerate(vs):
            rows[key].append(k + i, v)
    return rows, (joints, ts_ns, n), rejected


def _unpack_rows(role, msg, joints, ts_ns, n):
    """Return a message's first sample index, NPZ key, rows, row shape."""
    from ff_snap_ros.wire import layouts as itf
    j = len(joints)
    h_ns = ts_ns // n
    if role in _BLOCKS:
        k, v = itf.unpack_effort_block(msg, joints, ts_ns)
        return k, _BLOCKS[role], list(v), (j,)
    if role in _FIELDS:
        key, field = _FIELDS[role]
        k, v = itf.unpack_joint_values(msg, joints, ts_ns, field)
        return k, key, [v], (j,)
    if role == 'reference_fine':
        # r, r', r'' per point: (N, J, 3) -> (N, 3, J).
        k, v = itf.unpack_fine(msg, joints, ts_ns, h_ns, derivatives=3)
        v = np.transpose(v.reshape(-1, n, j, 3), (0, 1, 3, 2))
        return k, role, v, (n, 3, j)
    k, v = itf.unpack_fine(msg, joints, ts_ns, h_ns)
    return k, role, v.reshape(-1, n, j), (n, j)


class _Aligned:
    """The spooled rows on the run's periods; writes the NPZ from them."""

    def __init__(self, bag, rows, grid, last, block):
        if 'reference_fine' not in rows or 'output_fine' not in rows:
            raise ValueError('%s has no period with both reference_fine and '
                             'output_fine' % bag)
        self.joints, ts_ns, self.n = grid
        self.j = len(self.joints)
        self.block = block
        self.ref, ref_at = rows['reference_fine'].finish()
        self.out, out_at = rows['output_fine'].finish()
        ks = np.array(sorted(k for k in ref_at if k in out_at and (
            last is None or k <= last)), dtype=int)
        if not ks.size:
            raise ValueError('%s has no period with both reference_fine and '
                             'output_fine' % bag)
        self.ks = ks
        self.k0 = int(ks[0])
        self.rel = ks - self.k0
        self.ts = ts_ns / 1e9
        self.ri = np.array([ref_at[k] for k in ks])
        self.oi = np.array([out_at[k] for k in ks])
        self.per_k = {}
        for key in ('y', 'u', 'u_ff'):
            a = np.full((self.j, ks.size), np.nan)
            if key in rows:
                data, at = rows[key].finish()
                for i, k in enumerate(ks):
                    if k in at:
                        a[:, i] = data[at[k]]
            self.per_k[key] = a
        self.m = ks.size * self.n

    def _starts(self):
        return range(0, self.ks.size, self.block)

    def fine(self, src, idx, c=None):
        """Yield row jj of (J, K N): period after period, block by block."""
        for jj in range(self.j):
            for b0 in self._starts():
                sel = src[idx[b0:b0 + self.block]]
                sel = sel[:, :, c, jj] if c is not None else sel[:, :, jj]
                yield sel.reshape(-1)

    def errors(self):
        """Yield the blocks of e_fine = r_fine - y_fine."""
        for jj in range(self.j):
            for b0 in self._starts():
                r = self.ref[self.ri[b0:b0 + self.block]][:, :, 0, jj]
                y = self.out[self.oi[b0:b0 + self.block]][:, :, jj]
                yield (r - y).reshape(-1)

    def phases(self):
        """Yield the blocks of the phase labels (classified over the run)."""
        vmax = amax = 0.0
        for b0 in self._starts():
            blk = np.abs(self.ref[self.ri[b0:b0 + self.block]])
            vmax = max(vmax, float(blk[:, :, 1].max(initial=0.0)))
            amax = max(amax, float(blk[:, :, 2].max(initial=0.0)))
        vtol = 1e-9 * max(vmax, 1e-300)
        atol = 1e-9 * max(amax, 1e-300)
        for jj in range(self.j):
            for b0 in self._starts():
                blk = np.abs(self.ref[self.ri[b0:b0 + self.block]])
                lab = np.full(blk.shape[:2], 2, dtype=np.int8)
                lab[blk[:, :, 1, jj] > vtol] = 1
                lab[blk[:, :, 2, jj] > atol] = 0
                yield lab.reshape(-1)

    def t_fine(self):
        """Yield the blocks of t_fine."""
        n, ts = self.n, self.ts
        for b0 in self._starts():
            r = self.rel[b0:b0 + self.block]
            yield (r[:, None] * ts + np.arange(n)[None, :]
                   * (ts / n)).reshape(-1)

    def write(self, f):
        """Write the NPZ to the open file ``f``."""
        j, m = self.j, self.m
        with zipfile.ZipFile(f, 'w', zipfile.ZIP_STORED,
                             allowZip64=True) as zf:
            small = dict(joints=np.array(self.joints), ts=np.float64(self.ts),
                         substeps=np.int64(self.n),
                         first_index=np.int64(self.k0), k=self.rel,
                         t=self.rel * self.ts)
            _write_arrays(zf, small)
            _write_member(zf, 't_fine', (m,), float, self.t_fine())
            for key, src, idx, c in (('r_fine', self.ref, self.ri, 0),
                                     ('v_fine', self.ref, self.ri, 1),
                                     ('a_fine', self.ref, self.ri, 2),
                                     ('y_fine', self.out, self.oi, None)):
                _write_member(zf, key, (j, m), float, self.fine(src, idx, c))
            _write_member(zf, 'e_fine', (j, m), float, self.errors())
            _write_member(zf, 'phase', (j, m), np.int8, self.phases())
            _write_arrays(zf, self.per_k)


def _write_arrays(zf, arrays):
    """Write whole .npy members of an NPZ, one per array."""
    for key, val in arrays.items():
        with zf.open(key + '.npy', 'w', force_zip64=True) as mf:
            np.lib.format.write_array(mf, np.asanyarray(val),
                                      allow_pickle=False)


def main(argv=None):
    """Console script ``bag_to_npz``: convert recorded bags to NPZ."""
    parser = argparse.ArgumentParser(
        prog='bag_to_npz', description='Convert an ff_snap_ros run bag '
        '(rosbag2, MCAP) into the NPZ schema of '
        'ff_snap_ros.recording.records.')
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
