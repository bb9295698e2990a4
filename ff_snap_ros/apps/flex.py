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
Task flexibility over the ROS loop: ``make flex``.

theta is learned by ILC over the ROS loop on the training move
(:func:`ff_snap_ros.apps.tuner.learn`: trials through the nodes, theta set on
feedforward_node's parameter service) and applied unchanged to every move
of :func:`ff_snap_ros.core.transfer.move_family`, each run through the
ROS loop.  Beside it, each move's own optimum: theta where the same ILC
converges on that move (:func:`ff_snap_ros.core.ilc.converged`, computed
offline), run through the ROS loop too.  PTC (no theta) runs on every move
as well.  Every ROS run is compared with the offline loop on the same
theta (largest relative difference of all metrics), so the offline and ROS
figures are the same numbers.

The ROS glue of :mod:`ff_snap_ros.core.transfer`, beside
:mod:`ff_snap_ros.apps.tuner`, whose
:class:`~ff_snap_ros.apps.tuner.RosTrials` it uses: one bringup per move
and method, its runs differing in theta only.
"""

import os
import re

import numpy as np

from ff_snap_ros.apps.demo import max_relative_difference, summary_of
from ff_snap_ros.apps.tuner import learn, RosTrials
from ff_snap_ros.core import feedforward as ffm
from ff_snap_ros.core import ilc, loop, methods
from ff_snap_ros.core.errors import ConfigurationError
from ff_snap_ros.recording import records

__all__ = ['over_ros', 'plot', 'run_member', 'transfer_over_ros']


def _slug(name):
    return re.sub(r'[^A-Za-z0-9]+', '_', name).strip('_')


def run_member(member, method, thetas, out, orders=ffm.DEFAULT_ORDERS,
               processes=False, domain_id=None):
    """
    Run one move through the ROS loop with each theta of ``thetas``.

    Parameters
    ----------
    member : ff_snap_ros.core.experiment.Setup
        The move.
    method : str
        A method of :data:`ff_snap_ros.core.methods.METHODS`.
    thetas : list of (ndarray (J, B) or None)
        One run each (None: the node's theta; what PTC takes).
    out : str
        Folder of the logger's run files.
    orders, processes, domain_id
        As :func:`ff_snap_ros.apps.tuner.learn`.

    Returns
    -------
    list of dict
        Per theta: ``rms`` (RMS e(t) over ROS, all joints) and
        ``ros_vs_offline`` (largest relative difference of all metrics
        against the offline loop with the same theta).

    """
    os.makedirs(out, exist_ok=True)
    got = []
    with RosTrials(member, method, orders, out, processes, domain_id) as rt:
        for th in thetas:
            ros = summary_of(rt.run(th))
            off = loop.run_method(member, method, theta=th,
                                  orders=orders).summary()
            got.append(dict(rms=float(ros['all']['rms']),
                            ros_vs_offline=max_relative_difference(ros, off)))
    return got


def transfer_over_ros(setup, family, method, trials=2,
                      orders=ffm.DEFAULT_ORDERS, out='.', own_over_ros=True,
                      processes=False, domain_id=None, progress=print):
    """
    Learn theta over ROS on ``setup``, run it over ROS on every member.

    Parameters
    ----------
    setup : ff_snap_ros.core.experiment.Setup
        The training move.
    family : list of (str, Setup)
        The unseen moves (:func:`ff_snap_ros.core.transfer.move_family`).
    method : str
        A method with a theta ('bd', 'mr', 'sampled_half', ...) or a model
        inversion ('ptc': no learning, one run per move).
    trials : int
        ILC trials over ROS on the training move (the model gradient is
        exact here, so the second trial is already at the optimum).
    orders : sequence of int
        Basis derivative orders.
    out : str
        Folder of the run files (one subfolder per method and move).
    own_over_ros : bool
        Run each move's own optimum through ROS too (else: its offline
        figure, the ROS loop being checked against the offline one with
        the transferred theta on the same move).
    processes, domain_id
        As :func:`ff_snap_ros.apps.tuner.learn`.
    progress : callable or None
        Called with a line of text per move.

    Returns
    -------
    dict
        ``theta`` (learned over ROS, (B,); None for an inversion),
        ``theta_offline`` (where ILC converges offline), ``training``
        (RMS e(t) per ROS trial) and ``rows``: per move ``name``,
        ``samples``, ``transferred``, ``own`` (nan with ``note`` where the
        move has no own optimum), ``lower_bound`` and ``ros_vs_offline``
        (the largest over its ROS runs).

    """
    say = progress or (lambda *_: None)
    m = methods.method(method)
    base = os.path.join(out, m.name)
    res = dict(method=m.name, theta=None, theta_offline=None, training=[],
               rows=[])
    theta = (_train(setup, m, trials, orders, base, processes, domain_id,
                    res, say) if m.learnable else None)
    for name, member in family:
        row = _member_row(name, member, m, theta, orders,
                          os.path.join(base, _slug(name)), own_over_ros,
                          processes, domain_id)
        res['rows'].append(row)
        say('  %-28s %s RMS %.3e%s (ROS vs offline %.1e)'
            % (name, 'transferred' if m.learnable else 'PTC',
               row['transferred'], ', own %.3e' % row['own']
               if m.learnable else '', row['ros_vs_offline']))
    return res


def _train(setup, m, trials, orders, base, processes, domain_id, res, say):
    """Learn theta over ROS on the training move; fill ``res``; theta."""
    learned = learn(setup, m.name, trials=trials, orders=orders,
                    ros=True, out=os.path.join(base, 'training'),
                    processes=processes, domain_id=domain_id,
                    progress=None)
    theta = np.asarray(learned['thetas'][-1]).reshape(
        setup.n_joints, len(orders))[0]
    res['theta'] = theta.tolist()
    res['theta_offline'] = ilc.converged(
        setup, orders, m.name)[0][0].tolist()
    res['training'] = learned['errors']
    say('%s: theta learned over ROS in %d trials: %s (RMS %s)'
        % (m.name, trials, np.array2string(theta, precision=5),
           ', '.join('%.3e' % e for e in learned['errors'])))
    return theta


def _member_row(name, member, m, theta, orders, out, own_over_ros,
                processes, domain_id):
    """Run one unseen move over ROS; its row of :func:`transfer_over_ros`."""
    note, own = '', None
    runs = [None]
    if m.learnable:
        runs = [np.tile(theta, (member.n_joints, 1))]
        try:
            own, _ = ilc.converged(member, orders, m.name)
            if own_over_ros:
                runs.append(own)
        except ConfigurationError as exc:
            note = str(exc)
    got = run_member(member, m.name, runs, out, orders, processes,
                     domain_id)
    if own is None:
        own_rms = float('nan')
    elif own_over_ros:
        own_rms = got[1]['rms']
    else:
        own_rms = float(loop.run_method(member, m.name, theta=own,
                                        orders=orders)
                        .summary()['all']['rms'])
    _, e = ilc.lower_bound(member, plant='true')
    return dict(name=name, samples=member.samples,
                transferred=got[0]['rms'], own=own_rms, note=note,
                lower_bound=float(np.sqrt(np.mean(e ** 2))),
                ros_vs_offline=max(g['ros_vs_offline'] for g in got))


def over_ros(setup, family, method_names=('bd', 'mr', 'sampled_half', 'ptc'),
             **kwargs):
    """Return :func:`transfer_over_ros` of each method, by name."""
    return {name: transfer_over_ros(setup, family, name, **kwargs)
            for name in method_names}


def plot(path, result, ptc=None, title=None):
    """
    Write the PNG of one method: RMS e(t) per move.

    Parameters
    ----------
    path : str
        PNG file.
    result : dict
        :func:`transfer_over_ros` of the method.
    ptc : dict, optional
        :func:`transfer_over_ros` of 'ptc', drawn beside it.
    title : str, optional
        Default: from the method's label.

    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    rows = result['rows']
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.semilogy(x, [r['transferred'] for r in rows], 'o-',
                label='theta learned on the paper\'s move (transferred)')
    ax.semilogy(x, [r['own'] for r in rows], 's--',
                label='own optimum (ILC converged on the move)')
    if ptc is not None:
        ax.semilogy(x, [r['transferred'] for r in ptc['rows']], '^:',
                    label='PTC (nominal model, no theta)')
    ax.semilogy(x, [r['lower_bound'] for r in rows], 'k_', ms=14,
                label='lower bound (free u_ff, offline)')
    ax.set_xticks(x)
    ax.set_xticklabels([r['name'] for r in rows], rotation=30, ha='right',
                       fontsize=8)
    ax.set_ylabel('RMS e(t) over the ROS loop [rad]')
    ax.set_title(title or 'Task flexibility: %s, basis (1, 2, 4)'
                 % methods.method(result['method']).label)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    records.atomic_write(path, lambda f: fig.savefig(f, format='png',
                                                     dpi=120))
    plt.close(fig)
