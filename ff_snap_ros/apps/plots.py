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

"""PNG plots in the spirit of the paper's figures (matplotlib, Agg)."""

import math

import numpy as np

from ff_snap_ros.recording.records import atomic_write

__all__ = ['bode', 'errors']

_PHASE_COLOURS = {0: '#f4d6a0', 1: '#cfe3f5'}
_PHASE_NAMES = {0: 'acceleration', 1: 'constant velocity'}


def _figure(**kw):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt, plt.subplots(**kw)


def _save(fig, plt, path):
    atomic_write(path, lambda f: fig.savefig(f, format='png', dpi=120))
    plt.close(fig)
    return path


def _shade(ax, t, labels):
    """Shade the acceleration and constant-velocity phases."""
    seen = set()
    edges = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [labels.size]])
    for a, b in zip(starts, ends):
        code = int(labels[a])
        if code in _PHASE_COLOURS:
            ax.axvspan(t[a], t[min(b, t.size - 1)],
                       color=_PHASE_COLOURS[code], lw=0,
                       label=None if code in seen else _PHASE_NAMES[code])
            seen.add(code)


def errors(path, t_fine, curves, labels=None, title='Tracking error e(t)',
           unit='rad'):
    """
    Fig. 8: e(t) of several methods on one axis, phases shaded.

    Parameters
    ----------
    path : str
        PNG to write.
    t_fine : ndarray, shape (M,)
        Fine-grid times [s].
    curves : dict
        Label -> e(t), shape (M,).
    labels : ndarray, shape (M,), optional
        Phase labels (``metrics.classify_phases``) for the shading.
    title : str
        Plot title.
    unit : str
        Unit of the position.

    """
    plt, (fig, ax) = _figure(figsize=(9, 4.5))
    if labels is not None:
        _shade(ax, t_fine, np.asarray(labels))
    for name, e in curves.items():
        ax.plot(t_fine, e, lw=1.0, label=name)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('e(t) [%s]' % unit)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    return _save(fig, plt, path)


def bode(path, model, ts, f_min=1.0, f_max=None):
    """Fig. 6: Bode diagram of G_c and G_d, Nyquist frequency marked."""
    from ff_snap_ros.core import plant as pl
    nyq = 0.5 / ts
    f_max = f_max or 5 * nyq
    f = np.logspace(math.log10(f_min), math.log10(f_max), 2000)
    gc = pl.frequency_response(model, 2 * np.pi * f)
    fd = f[f < nyq]
    gd = pl.frequency_response_d(model, ts, 2 * np.pi * fd)
    plt, (fig, (ax1, ax2)) = _figure(nrows=2, sharex=True, figsize=(7, 6))
    ax1.semilogx(f, 20 * np.log10(np.abs(gc)), label='continuous $G_c$')
    ax1.semilogx(fd, 20 * np.log10(np.abs(gd)), '--',
                 label='discrete $G_d$ (ZOH)')
    ax2.semilogx(f, np.degrees(np.unwrap(np.angle(gc))))
    ax2.semilogx(fd, np.degrees(np.unwrap(np.angle(gd))), '--')
    for ax in (ax1, ax2):
        ax.axvline(nyq, color='k', ls=':', lw=1)
        ax.grid(True, which='both', alpha=0.3)
    ax1.set_ylabel('magnitude [dB]')
    ax2.set_ylabel('phase [deg]')
    ax2.set_xlabel('frequency [Hz]  (dotted: Nyquist %.0f Hz)' % nyq)
    ax1.legend()
    fig.tight_layout()
    return _save(fig, plt, path)
