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
Discrete-time feedback controller K and sampled-data stability margins.

K is a PID in series form with a tamed derivative and a low-pass, optionally
followed by a notch, designed in continuous time and discretised by the
bilinear (Tustin) map with pre-warping at the bandwidth:

``K(s) = kp (1 + wi/s) (1 + s/wd)/(1 + s/wt) wlp^2/(s^2 + 2 b wlp s + wlp^2)``

with ``wd = wc/alpha``, ``wt = wc*alpha``, ``wi = wc/beta`` and ``kp`` such
that ``|K(j wc) / (m (j wc)^2)| = 1``: a rigid-body loop crossing over at
``wc = 2 pi bandwidth``.  A notch ``(s^2 + 2 zz wn s + wn^2)/(s^2 + 2 zp wn
s + wn^2)`` may be added at ``wn``.

Margins are those of the sampled-data loop ``L(z) = K(z) G_d(z)``, with
``G_d`` the exact ZOH discretisation of the plant, on ``0 < w < pi/Ts``:
gain margin, phase margin and modulus margin ``min |1 + L|``.  Stability is
decided from the closed-loop poles, not from the margins.
"""

from dataclasses import dataclass, field
import math

import numpy as np
from scipy import signal

from . import paper
from .errors import ConfigurationError
from .plant import discretize


def _doc(text, low, high):
    """Field metadata: description (units) and parameter range."""
    return dict(doc=text, low=low, high=high)


__all__ = ['Controller', 'ControllerDesign', 'Margins', 'design',
           'check_delay', 'largest_stable_delay',
           'loop_frequency_response', 'margins']


@dataclass(frozen=True)
class ControllerDesign:
    """
    Parameters of K; the defaults suit the paper's two-inertia stage.

    The defaults (8 Hz, lead ratio 3, integrator at wc/5, no extra
    low-pass) give on the paper's plant at 5 ms: gain margin 12.8 dB,
    phase margin 34.7 deg, modulus margin 0.57 (``test_control.py``).  The
    54 Hz resonance (k = -1, non-collocated) is phase-stabilised: an extra
    low-pass costs margin there (30 Hz: modulus margin 0.20).

    Attributes
    ----------
    bandwidth : float
        Rigid-body crossover [Hz], > 0 and below the Nyquist frequency.
    mass : float
        Nominal mass for the gain [kg].
    alpha : float
        Lead ratio (zero at wc/alpha, pole at wc*alpha), >= 1.
    beta : float
        Integrator zero at wc/beta (inf: no integrator).
    lowpass : float
        Second-order low-pass corner [Hz] (inf: none).
    lowpass_damping : float
    notch : float
        Notch frequency [Hz] (0: none).
    notch_zeta_zero, notch_zeta_pole : float
        Damping of the notch zeros and poles (depth zz/zp).

    """

    bandwidth: float = field(default=paper.CONTROLLER['bandwidth'],
                             metadata=_doc('Rigid-body crossover [Hz].',
                                           0.0, 1e6))
    mass: float = field(default=paper.MODAL['m'], metadata=_doc(
        'Nominal mass for the gain [kg].', 0.0, 1e9))
    alpha: float = field(default=paper.CONTROLLER['alpha'], metadata=_doc(
        'Lead ratio (zero at wc/alpha, pole at wc*alpha).', 1.0, 1e6))
    beta: float = field(default=paper.CONTROLLER['beta'], metadata=_doc(
        'Integrator zero at wc/beta (inf: no integrator).', 0.0, math.inf))
    lowpass: float = field(default=math.inf, metadata=_doc(
        'Second-order low-pass corner [Hz] (inf: none).', 0.0, math.inf))
    lowpass_damping: float = field(default=0.7, metadata=_doc(
        'Damping of the low-pass.', 0.0, 100.0))
    notch: float = field(default=0.0, metadata=_doc(
        'Notch frequency [Hz] (0: none).', 0.0, 1e6))
    notch_zeta_zero: float = field(default=0.02, metadata=_doc(
        'Damping of the notch zeros.', 0.0, 100.0))
    notch_zeta_pole: float = field(default=0.5, metadata=_doc(
        'Damping of the notch poles.', 0.0, 100.0))

    def __post_init__(self):
        """Validate the design parameters."""
        for name in ('bandwidth', 'mass', 'lowpass_damping', 'alpha',
                     'beta', 'lowpass', 'notch_zeta_zero',
                     'notch_zeta_pole'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0) or math.isnan(v):
                raise ConfigurationError('%s must be > 0, got %r' % (name, v))
        for name in ('bandwidth', 'mass'):
            if not math.isfinite(getattr(self, name)):
                raise ConfigurationError('%s must be finite' % name)
        if self.alpha < 1:
            raise ConfigurationError('alpha must be >= 1, got %r' % self.alpha)
        if not (self.notch >= 0 and math.isfinite(self.notch)):
            raise ConfigurationError(
                'notch must be finite and >= 0 (0: off), got %r' %
                (self.notch,))

    def continuous(self):
        """``(num, den)`` of K(s), highest power first."""
        wc = 2 * math.pi * self.bandwidth
        num = np.array([1.0 / (wc / self.alpha), 1.0])
        den = np.array([1.0 / (wc * self.alpha), 1.0])
        if math.isfinite(self.beta):
            num = np.polymul(num, [1.0, wc / self.beta])
            den = np.polymul(den, [1.0, 0.0])
        if math.isfinite(self.lowpass):
            wl = 2 * math.pi * self.lowpass
            num = np.polymul(num, [wl * wl])
            den = np.polymul(den, [1.0, 2 * self.lowpass_damping * wl,
                                   wl * wl])
        if self.notch > 0:
            wn = 2 * math.pi * self.notch
            num = np.polymul(num, [1.0, 2 * self.notch_zeta_zero * wn,
                                   wn * wn])
            den = np.polymul(den, [1.0, 2 * self.notch_zeta_pole * wn,
                                   wn * wn])
        s = 1j * wc
        gain = abs(self.mass * s * s) / abs(np.polyval(num, s)
                                            / np.polyval(den, s))
        return num * gain, den


def design(spec, ts):
    """
    Discretise K by Tustin with pre-warping at the bandwidth.

    Parameters
    ----------
    spec : ControllerDesign
        The continuous-time design.
    ts : float
        Sampling time [s].

    Returns
    -------
    b, a : ndarray
        Discrete transfer function ``K(z) = b(z)/a(z)``, ``a[0] = 1``.

    """
    if not (ts > 0 and math.isfinite(ts)):
        raise ConfigurationError('ts must be finite and > 0, got %r' % (ts,))
    if spec.bandwidth >= 0.5 / ts:
        raise ConfigurationError(
            'bandwidth must be below the Nyquist frequency '
            '%.1f Hz, got %r' %
            (0.5 / ts, spec.bandwidth))
    num, den = spec.continuous()
    wc = 2 * math.pi * spec.bandwidth
    bz, az = signal.bilinear(num, den, fs=wc / (2 * math.tan(wc * ts / 2)))
    bz = np.atleast_1d(bz) / az[0]
    az = np.atleast_1d(az) / az[0]
    return bz, az


class Controller:
    """
    Streaming discrete-time K for J joints (direct form II transposed).

    Parameters
    ----------
    b, a : array_like
        ``K(z) = b(z)/a(z)`` with ``a[0] = 1`` (from :func:`design`).
    n_joints : int

    """

    def __init__(self, b, a, n_joints=1):
        b = np.asarray(b, dtype=float)
        a = np.asarray(a, dtype=float)
        n = max(b.size, a.size)
        self.b = np.pad(b, (0, n - b.size)) / a[0]
        self.a = np.pad(a, (0, n - a.size)) / a[0]
        self.n_joints = int(n_joints)
        self._z = np.zeros((self.n_joints, n - 1))
        self._u = np.zeros(self.n_joints)

    def reset(self):
        """Zero the controller state."""
        self._z[:] = 0.0

    def step(self, e):
        """One sample: error e[k] (J,) in, command u_fb[k] (J,) out."""
        e = np.asarray(e, dtype=float).reshape(self.n_joints)
        z, b, a = self._z, self.b, self.a
        u = self._u
        np.multiply(b[0], e, out=u)
        if z.shape[1]:
            u += z[:, 0]
            for i in range(z.shape[1] - 1):
                z[:, i] = z[:, i + 1] + b[i + 1] * e - a[i + 1] * u
            z[:, -1] = b[-1] * e - a[-1] * u
        return u


@dataclass(frozen=True)
class Margins:
    """
    Sampled-data loop margins.

    Attributes
    ----------
    stable : bool
        All closed-loop poles inside the unit circle.
    gain_margin : float
        Smallest 1/|L| at a -180 deg crossing with |L| < 1, i.e. the gain
        increase that destabilises the loop (inf if none) [-].
    gain_margin_db : float
    phase_margin : float
        Smallest distance of the phase to -180 deg (mod 360 deg) over all
        |L| = 1 crossings [deg]; a phase-stabilised resonance that lifts
        |L| above 1 adds crossings, and counts with its own distance.
    modulus_margin : float
        ``min |1 + L|`` over the grid [-].
    crossover : float
        First gain crossover [Hz].
    peak_sensitivity_db : float
        ``max |S|`` in dB (= -20 log10 modulus margin).

    """

    stable: bool
    gain_margin: float
    gain_margin_db: float
    phase_margin: float
    modulus_margin: float
    crossover: float
    peak_sensitivity_db: float


def loop_frequency_response(model, b, a, ts, f, delay=0.0):
    """``L(e^{j 2 pi f Ts}) = K G_d`` at ``f`` [Hz], actuation ``delay`` [s]."""
    from .plant import frequency_response_d
    f = np.asarray(f, dtype=float)
    w = 2 * math.pi * f
    z = np.exp(1j * w * ts)
    k = np.polyval(b[::-1], 1 / z) / np.polyval(a[::-1], 1 / z)
    return k * frequency_response_d(model, ts, w, delay)


def _closed_loop_poles(model, b, a, ts, delay=0.0):
    phi, gam, c = discretize(model, ts, delay)
    ak, bk, ck, dk = signal.tf2ss(b, a)
    n, nk = phi.shape[0], ak.shape[0]
    # e = -y (r = 0): u = ck xk - dk y, xk+ = ak xk - bk y.
    acl = np.zeros((n + nk, n + nk))
    acl[:n, :n] = phi - np.outer(gam, c) * dk[0, 0]
    acl[:n, n:] = np.outer(gam, ck[0])
    acl[n:, :n] = -np.outer(bk[:, 0], c)
    acl[n:, n:] = ak
    return np.linalg.eigvals(acl)


def margins(model, b, a, ts, points=20000, delay=0.0):
    """
    Gain, phase and modulus margins of the sampled-data loop.

    Parameters
    ----------
    model : ModalModel
        The plant (nominal or true).
    b, a : array_like
        K(z).
    ts : float
        Sampling time [s].
    points : int
        Log-spaced frequency points up to the Nyquist frequency.
    delay : float
        Actuation delay D [s]: u[k] acts on ``[k Ts + D, (k+1) Ts + D)``
        (:func:`~.plant.discretize`).

    Returns
    -------
    Margins

    """
    f = np.logspace(-2, math.log10(0.5 / ts), points)[:-1]
    loop = loop_frequency_response(model, b, a, ts, f, delay)
    mag = np.abs(loop)
    ph = np.unwrap(np.angle(loop))
    stable = bool(np.all(np.abs(_closed_loop_poles(model, b, a, ts,
                                                   delay)) < 1))
    # Gain crossings |L| = 1.
    pms, xover = [], math.nan
    for i in np.nonzero(np.diff(np.sign(mag - 1.0)))[0]:
        t = (0.0 - math.log(mag[i])) / (math.log(mag[i + 1])
                                        - math.log(mag[i]))
        phase = ph[i] + t * (ph[i + 1] - ph[i])
        # Distance of the phase to the nearest -180 deg + n 360 deg.
        pms.append(abs((math.degrees(phase) % 360.0) - 180.0))
        if math.isnan(xover):
            xover = f[i] + t * (f[i + 1] - f[i])
    # Phase crossings at -180 deg (mod 360).
    gms = []
    shifted = (ph + math.pi) / (2 * math.pi)
    for i in np.nonzero(np.diff(np.floor(shifted)))[0]:
        peak = max(mag[i], mag[i + 1])
        if peak < 1.0:       # crossings above |L| = 1 bound a gain decrease
            gms.append(1.0 / peak)
    gm = min(gms) if gms else math.inf
    mm = float(np.min(np.abs(1 + loop)))
    return Margins(stable=stable, gain_margin=gm,
                   gain_margin_db=20 * math.log10(gm) if gm > 0 else -math.inf,
                   phase_margin=min(pms) if pms else math.inf,
                   modulus_margin=mm, crossover=xover,
                   peak_sensitivity_db=-20 * math.log10(mm))


def largest_stable_delay(model, b, a, ts, step=50e-6):
    """
    Return the largest D [s] up to which the loop stays stable, on a grid.

    Scans the actuation delay from 0 in steps of ``step`` (whole ns) up
    to :data:`~.plant.MAX_DELAY_PERIODS` periods and returns the last
    delay before the first unstable one (0.0 if even D = 0 is unstable).
    """
    from .plant import MAX_DELAY_PERIODS
    step_ns = max(1, round(step * 1e9))
    last = None
    for d_ns in range(0, round(MAX_DELAY_PERIODS * ts * 1e9) + 1, step_ns):
        poles = _closed_loop_poles(model, b, a, ts, d_ns / 1e9)
        if not np.all(np.abs(poles) < 1):
            break
        last = d_ns / 1e9
    return 0.0 if last is None else last


def check_delay(model, b, a, ts, delay):
    """
    Return the margins with actuation delay ``delay`` [s], or refuse it.

    Raises
    ------
    ConfigurationError
        The nominal loop with this delay is unstable; the message gives
        the largest stable delay of this K.

    """
    m = margins(model, b, a, ts, points=4000, delay=delay)
    if not m.stable:
        raise ConfigurationError(
            'actuation_delay %.6g s makes the nominal loop unstable (a '
            'closed-loop pole outside the unit circle); the largest stable '
            'delay with this K is about %.6g s' % (
                delay, largest_stable_delay(model, b, a, ts)))
    return m
