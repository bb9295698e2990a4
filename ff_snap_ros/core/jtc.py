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
The feedforward as JointTrajectoryController points, and a model of JTC.

ros2_controllers' ``joint_trajectory_controller`` (JTC) samples the
trajectory it holds at its own update rate and interpolates between the
points; the effort of a point is interpolated **linearly**.  u_ff is a
zero-order-hold signal (``u_ff[k]`` over ``[k Ts, (k+1) Ts)``), so one
point per sample would turn it into a ramp from ``u_ff[k]`` to
``u_ff[k+1]`` (a first-order hold, half a sample early on average).

Point spacing (:func:`zoh_points`): two points per sample k, at ``k Ts``
and at ``(k+1) Ts - eps``, both with ``effort = u_ff[k]``.  Between them
the linear interpolation is constant; only inside the ``eps`` gap it
ramps to ``u_ff[k+1]``.  A JTC whose updates fall on the grid never
samples that gap when ``eps`` is shorter than its update period; one off
the grid falls into it with probability ``eps / Ts`` per sample.  The
second point's ``r, r', r''`` come from sample k+1 by a Taylor expansion
back by ``eps`` with ``r'''`` and ``r''''``: exact for a snap that is
constant over the gap (the planner's references are piecewise quartic);
a snap switch inside the gap or on the sample instant (every switch of a
``quantize`` plan) puts derivative d off by at most ``|jump of r''''|
eps^(4-d) / (4-d)!``: 1.6e-7 in r'' for a jump of 3.1e5 at 1 us.

The model (:class:`JtcModel`, :func:`sample`, :func:`interpolate`) follows
``joint_trajectory_controller/src/trajectory.cpp`` (T) and
``src/joint_trajectory_controller.cpp`` (J) of ros2_controllers'
``jazzy`` branch (commit ed360c97d6e9, package 4.42.1); line numbers refer
to that commit (``docs/ros2_control.md``, section 3):

* a new message replaces the held trajectory entirely (J:1385-1398,
  T:101-107); a zero stamp means the time of its first sample
  (T:128-131);
* before the first point: interpolation from the state at the first sample
  (``splines``) or that state itself (``none``) (T:148-169); inside a
  segment ``t0 <= t < t1``: interpolation between its points
  (``splines``) or the next point (``none``) (T:173-205); after the last
  point: the last point, held, missing fields zero (T:208-253);
* :func:`interpolate` is ``interpolate_between_points`` (T:256-407): the
  time clamped to the segment (then no velocity/acceleration terms), the
  effort linear, the position linear, cubic or quintic by the fields
  present;
* every update samples ``state_desired_`` at the update time and
  ``command_next_`` one update period later (J:321-329); an effort-only
  JTC writes ``command_next_.effort`` plus its PID (J:412-448), so the
  effort it applies over ``[t, t + dt)`` is the trajectory's at ``t +
  dt``; with ``position, effort`` interfaces it writes
  ``state_desired_.effort`` (``lead=False``).

What the model leaves out: the PID (its gains are zero here, or it is the
caller's), ``ff_velocity_scale`` (default 0), speed scaling, tolerances and
goal handling, joint reordering and partial goals.  Pure numpy, no rclpy.
"""

from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError

__all__ = ['JtcModel', 'Point', 'Trajectory', 'ZohWindow', 'effort_study',
           'hold_on_grid', 'interpolate', 'naive_points',
           'run_loop_with_effort', 'sample', 'validate', 'zoh_points']

#: ``std::numeric_limits<float>::epsilon()``, the end-velocity test (J).
_FLOAT_EPS = float(np.finfo(np.float32).eps)


@dataclass
class Point:
    """
    One trajectory point (or a sampled state), per joint.

    ``velocities``, ``accelerations`` and ``effort`` may be ``None`` (an
    empty field of the message).
    """

    positions: np.ndarray
    velocities: np.ndarray = None
    accelerations: np.ndarray = None
    effort: np.ndarray = None


@dataclass
class Trajectory:
    """
    A JointTrajectory as JTC holds it.

    Attributes
    ----------
    stamp_ns : int
        ``header.stamp`` [ns]; 0 means "at the first sample".
    times_ns : ndarray of int, shape (P,)
        ``time_from_start`` of each point [ns].
    positions, velocities, accelerations, effort : ndarray, shape (P, J)
        ``None`` for an empty field (velocities, accelerations, effort).

    """

    stamp_ns: int
    times_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray = None
    accelerations: np.ndarray = None
    effort: np.ndarray = None

    def point(self, i):
        """Return point ``i``."""
        def row(a):
            return None if a is None else a[i]
        return Point(self.positions[i], row(self.velocities),
                     row(self.accelerations), row(self.effort))

    def __len__(self):
        """Return the number of points."""
        return len(self.times_ns)


# -- the points the feedforward node publishes ----------------------------------

def zoh_points(states, u_ff, ts_ns, hold_end_ns):
    """
    Two points per sample: ``u_ff`` held, as JTC interpolates it.

    Parameters
    ----------
    states : ndarray, shape (P + 1, J, 5)
        ``[r, r', r'', r''', r'''']`` of samples ``k0 .. k0 + P``; the last
        one only gives the end point of sample ``k0 + P - 1``.
    u_ff : ndarray, shape (P, J)
        Feedforward of samples ``k0 .. k0 + P - 1``.
    ts_ns : int
        Control period [ns].
    hold_end_ns : int
        ``eps``: the second point of sample k is at ``(k+1) Ts - eps``;
        ``0 < eps < Ts``.

    Returns
    -------
    Trajectory
        Stamp 0 (the caller stamps it ``k0 Ts``); ``times_ns`` ``p Ts`` and
        ``(p+1) Ts - eps`` for p = 0 .. P-1; ``effort`` ``u_ff[p]`` at both.

    """
    states = np.asarray(states, dtype=float)
    u_ff = np.asarray(u_ff, dtype=float)
    p = u_ff.shape[0]
    ts_ns, eps_ns = int(ts_ns), int(hold_end_ns)
    if not 0 < eps_ns < ts_ns:
        raise ConfigurationError('hold_end must lie in (0, Ts), got %d ns'
                                 % eps_ns)
    if states.shape[0] != p + 1 or states.shape[1:] != (u_ff.shape[1], 5):
        raise ConfigurationError(
            'states must have shape (%d, %d, 5), got %s'
            % (p + 1, u_ff.shape[1], states.shape))
    eps = eps_ns * 1e-9
    nxt = states[1:]
    r, v, a, j, s = (nxt[..., i] for i in range(5))
    back = np.stack([
        r - eps * (v - eps / 2 * (a - eps / 3 * (j - eps / 4 * s))),
        v - eps * (a - eps / 2 * (j - eps / 3 * s)),
        a - eps * (j - eps / 2 * s)], axis=-1)
    here = states[:p, :, :3]
    pts = np.empty((2 * p,) + here.shape[1:])
    pts[0::2] = here
    pts[1::2] = back
    times = np.empty(2 * p, dtype=np.int64)
    times[0::2] = np.arange(p) * ts_ns
    times[1::2] = (np.arange(p) + 1) * ts_ns - eps_ns
    return Trajectory(0, times, pts[..., 0], pts[..., 1], pts[..., 2],
                      np.repeat(u_ff, 2, axis=0))


def naive_points(states, u_ff, ts_ns):
    """
    One point per sample at ``k Ts`` (the spacing *not* used; for comparison).

    ``states`` (P, J, >= 3), ``u_ff`` (P, J); JTC then ramps the effort
    linearly from ``u_ff[k]`` to ``u_ff[k+1]``.
    """
    states = np.asarray(states, dtype=float)
    u_ff = np.asarray(u_ff, dtype=float)
    p = u_ff.shape[0]
    return Trajectory(0, np.arange(p, dtype=np.int64) * int(ts_ns),
                      states[:p, :, 0], states[:p, :, 1], states[:p, :, 2],
                      u_ff.copy())


class ZohWindow:
    """
    The newest feedforward samples as JTC points: feedforward_node's window.

    Reference samples (with their derivatives) and feedforward values
    arrive by absolute sample index; :meth:`take` returns the points of the
    last ``window`` contiguous samples k whose ``u_ff[k]`` and reference
    ``k + 1`` (for the end point) are known.  Each message therefore
    starts in the past and ends as far ahead as the feedforward is known,
    so the message that replaces the previous one in JTC agrees with it
    wherever both are defined.

    Parameters
    ----------
    n_joints : int
    ts_ns : int
        Control period [ns].
    window : int
        Samples per message (each gives two points).
    hold_end_ns : int
        See :func:`zoh_points`.

    """

    def __init__(self, n_joints, ts_ns, window, hold_end_ns):
        self.n_joints = int(n_joints)
        self.ts_ns = int(ts_ns)
        self.window = int(window)
        self.hold_end_ns = int(hold_end_ns)
        if self.window < 1:
            raise ConfigurationError('window must be >= 1, got %d'
                                     % self.window)
        if not 0 < self.hold_end_ns < self.ts_ns:
            raise ConfigurationError(
                'hold_end must lie in (0, Ts) = (0, %d) ns, got %d ns'
                % (self.ts_ns, self.hold_end_ns))
        self.reset()

    def reset(self):
        """Forget every sample."""
        self.states = {}
        self.values = {}

    def add_reference(self, k0, states):
        """Record reference samples ``k0 ..``, shape (P, J, 5)."""
        for p in range(states.shape[0]):
            self.states[int(k0) + p] = np.array(states[p, :, :5])
        self._trim()

    def add_feedforward(self, k, u):
        """Record ``u_ff[k]``, shape (J,)."""
        self.values[int(k)] = np.array(u, dtype=float)
        self._trim()

    def forget_from(self, k0):
        """Drop ``u_ff[k]`` for ``k >= k0``: the stream restarted at k0."""
        for k in [k for k in self.values if k >= k0]:
            del self.values[k]

    def _trim(self):
        # Keep a little more than a window behind the newest sample.
        for store in (self.states, self.values):
            if len(store) > 4 * self.window + 16:
                newest = max(store)
                for k in [k for k in store
                          if k < newest - 2 * self.window - 8]:
                    del store[k]

    def last(self):
        """Return the newest k that can be sent, or None."""
        for k in sorted(self.values, reverse=True):
            if k in self.states and k + 1 in self.states:
                return k
        return None

    def take(self):
        """
        Return ``(k_first, Trajectory)`` of the newest window, or None.

        The trajectory's ``times_ns`` are relative to ``k_first Ts``.
        """
        k_last = self.last()
        if k_last is None:
            return None
        k_first = k_last
        while (k_last - k_first + 1 < self.window
               and k_first - 1 in self.values
               and k_first - 1 in self.states):
            k_first -= 1
        ks = range(k_first, k_last + 2)
        states = np.stack([self.states[k] for k in ks])
        u = np.stack([self.values[k] for k in ks[:-1]])
        return k_first, zoh_points(states, u, self.ts_ns, self.hold_end_ns)


# -- JTC's rules (trajectory.cpp) -------------------------------------------------

def interpolate(time_a, a, time_b, b, t):
    """
    ``Trajectory::interpolate_between_points`` (T:256-407).

    Times in integer ns; returns a :class:`Point` with every field filled.
    """
    so_far = (int(t) - int(time_a)) * 1e-9
    between = (int(time_b) - int(time_a)) * 1e-9
    dim = len(a.positions)
    has_vel = a.velocities is not None and b.velocities is not None
    has_acc = a.accelerations is not None and b.accelerations is not None
    has_eff = a.effort is not None and b.effort is not None
    if so_far < 0.0:
        so_far = 0.0
        has_vel = has_acc = False
    if so_far > between:
        so_far = between
        has_vel = has_acc = False
    out = Point(np.zeros(dim), np.zeros(dim), np.zeros(dim), np.zeros(dim))
    if has_eff:
        slope = (b.effort - a.effort) / between if between != 0.0 else 0.0
        out.effort = a.effort + so_far * slope
    t1, t2, t3, t4, t5 = (so_far ** i for i in range(1, 6))
    p0, p1 = a.positions, b.positions
    if not has_vel and not has_acc:
        c1 = (p1 - p0) / between if between != 0.0 else np.zeros(dim)
        out.positions = p0 + t1 * c1
        out.velocities = c1 * np.ones(dim)
    elif has_vel and not has_acc:
        _cubic(out, a, b, between, (t1, t2, t3))
    elif has_vel and has_acc:
        _quintic(out, a, b, between, (t1, t2, t3, t4, t5))
    # (acceleration without velocity: JTC computes no positions at all;
    # positions stay zero, as the C++ leaves them.)
    return out


def _cubic(out, a, b, between, powers):
    """Fill ``out`` from the cubic through positions and velocities."""
    dim = len(a.positions)
    p0, p1 = a.positions, b.positions
    t1, t2, t3 = powers
    v0, v1 = a.velocities, b.velocities
    c2 = c3 = np.zeros(dim)
    if between != 0.0:
        tt = between
        c2 = (-3.0 * p0 + 3.0 * p1 - 2.0 * v0 * tt - v1 * tt) / tt ** 2
        c3 = (2.0 * p0 - 2.0 * p1 + v0 * tt + v1 * tt) / tt ** 3
    out.positions = p0 + t1 * v0 + t2 * c2 + t3 * c3
    out.velocities = v0 + t1 * 2.0 * c2 + t2 * 3.0 * c3
    out.accelerations = 2.0 * c2 + t1 * 6.0 * c3


def _quintic(out, a, b, between, powers):
    """Fill ``out`` from the quintic through positions to accelerations."""
    dim = len(a.positions)
    p0, p1 = a.positions, b.positions
    t1, t2, t3, t4, t5 = powers
    v0, v1 = a.velocities, b.velocities
    a0, a1 = a.accelerations, b.accelerations
    c3 = c4 = c5 = np.zeros(dim)
    if between != 0.0:
        tt = [between ** i for i in range(6)]
        c3 = (-20.0 * p0 + 20.0 * p1 - 3.0 * a0 * tt[2] + a1 * tt[2]
              - 12.0 * v0 * tt[1] - 8.0 * v1 * tt[1]) / (2.0 * tt[3])
        c4 = (30.0 * p0 - 30.0 * p1 + 3.0 * a0 * tt[2]
              - 2.0 * a1 * tt[2] + 16.0 * v0 * tt[1]
              + 14.0 * v1 * tt[1]) / (2.0 * tt[4])
        c5 = (-12.0 * p0 + 12.0 * p1 - a0 * tt[2] + a1 * tt[2]
              - 6.0 * v0 * tt[1] - 6.0 * v1 * tt[1]) / (2.0 * tt[5])
    c2 = 0.5 * a0
    out.positions = (p0 + t1 * v0 + t2 * c2 + t3 * c3 + t4 * c4
                     + t5 * c5)
    out.velocities = (v0 + t1 * 2.0 * c2 + t2 * 3.0 * c3
                      + t3 * 4.0 * c4 + t4 * 5.0 * c5)
    out.accelerations = (2.0 * c2 + t1 * 6.0 * c3 + t2 * 12.0 * c4
                         + t3 * 20.0 * c5)


def _zero_filled(pt, dim):
    def z(a):
        return np.zeros(dim) if a is None else np.array(a, dtype=float)
    return Point(np.array(pt.positions, dtype=float), z(pt.velocities),
                 z(pt.accelerations), z(pt.effort))


def _deduced(a, b, dim):
    """``deduce_from_derivatives`` (T:409-450): empty efforts become zeros."""
    if a.positions is None or b.positions is None:
        raise ConfigurationError('the model needs positions in every point')
    z = np.zeros(dim)
    return (Point(a.positions, a.velocities, a.accelerations,
                  z if a.effort is None else a.effort),
            Point(b.positions, b.velocities, b.accelerations,
                  z if b.effort is None else b.effort))


def sample(traj, start_ns, before_ns, before, t, method='splines'):
    """
    ``Trajectory::sample`` (T:109-254) at time ``t`` [ns].

    Parameters
    ----------
    traj : Trajectory
        The trajectory held.
    start_ns : int
        ``trajectory_start_time_``: the stamp, or the first sample's time
        if the stamp is 0 (T:128-131; :class:`JtcModel` resolves it).
    before_ns : int
        ``time_before_traj_msg_``: when the trajectory was first sampled.
    before : Point
        ``state_before_traj_msg_``.
    t : int
        Sample time [ns].
    method : {'splines', 'none'}
        JTC's ``interpolation_method``.

    Returns
    -------
    (Point, int) or (None, None)
        The state (fields zero-filled) and the segment: -1 before the first
        point, i inside segment ``[i, i+1)``, ``P - 1`` after the last
        point; None before ``before_ns`` (T:137-140: no sample).

    """
    t = int(t)
    dim = traj.positions.shape[1]
    if t < before_ns:
        return None, None
    first = start_ns + int(traj.times_ns[0])
    if t < first:
        if method == 'none':
            return _zero_filled(before, dim), -1
        a, b = _deduced(before, traj.point(0), dim)
        return interpolate(before_ns, a, first, b, t), -1
    abs_times = start_ns + np.asarray(traj.times_ns, dtype=np.int64)
    i = int(np.searchsorted(abs_times, t, side='right')) - 1
    if i < len(traj) - 1:
        if method == 'none':
            return _zero_filled(traj.point(i + 1), dim), i
        a, b = _deduced(traj.point(i), traj.point(i + 1), dim)
        return interpolate(abs_times[i], a, abs_times[i + 1], b, t), i
    return _zero_filled(traj.point(len(traj) - 1), dim), len(traj) - 1


def validate(traj, now_ns, allow_nonzero_velocity_at_trajectory_end=False):
    """
    Return why JTC's ``validate_trajectory_msg`` refuses ``traj``, or None.

    The checks that depend on the timing and the fields (J:1671-1812):
    points present; the last velocity zero unless
    ``allow_nonzero_velocity_at_trajectory_end``; a non-zero stamp whose
    end lies before ``now``; ``time_from_start`` strictly increasing; the
    per-point field lengths.  The effort length is not checked by JTC.
    """
    if len(traj) == 0:
        return 'Empty trajectory received.'
    dim = traj.positions.shape[1]
    if not allow_nonzero_velocity_at_trajectory_end \
            and traj.velocities is not None \
            and np.any(np.abs(traj.velocities[-1]) > _FLOAT_EPS):
        return 'Velocity of last trajectory point is not zero'
    if traj.stamp_ns != 0 and traj.stamp_ns + int(traj.times_ns[-1]) \
            < now_ns:
        return 'Received trajectory with non-zero start time that ends in ' \
            'the past'
    if np.any(np.diff(np.asarray(traj.times_ns)) <= 0):
        return 'Time between points is not strictly increasing'
    for name in ('positions', 'velocities', 'accelerations'):
        a = getattr(traj, name)
        if a is not None and a.shape[1] != dim:
            return 'Mismatch between joint_names size and %s' % name
    return None


class JtcModel:
    """
    An effort JTC with zero PID gains, update by update.

    Parameters
    ----------
    n_joints : int
    update_period_ns : int
        The controller's update period (``1e9 / update_rate``, truncated
        to ns as J:1115 does).
    lead : bool
        True: effort-only command interface, the written effort is
        ``command_next_`` (sampled one period ahead); False: ``position,
        effort``, the written effort is ``state_desired_``'s.
    method : {'splines', 'none'}
    allow_nonzero_velocity_at_trajectory_end : bool
        JTC's parameter (default there: false).

    Attributes
    ----------
    command : ndarray (J,)
        The effort written last (the effort command interface): zero at
        activation, as the hold message's (J:1228, J:2083-2086).
    rejected : list of str
        Why each refused message was refused.

    """

    def __init__(self, n_joints, update_period_ns, lead=True,
                 method='splines',
                 allow_nonzero_velocity_at_trajectory_end=True):
        if method not in ('splines', 'none'):
            raise ConfigurationError("method must be 'splines' or 'none'")
        self.dim = int(n_joints)
        self.period = int(update_period_ns)
        self.lead = bool(lead)
        self.method = method
        self.allow_nonzero = bool(allow_nonzero_velocity_at_trajectory_end)
        self.command = np.zeros(self.dim)
        self.desired = None
        self.rejected = []
        self._new = None
        self._traj = None

    def receive(self, traj, now_ns):
        """Validate and keep ``traj`` for the next update (topic callback)."""
        reason = validate(traj, now_ns, self.allow_nonzero)
        if reason is not None:
            self.rejected.append(reason)
            return False
        self._new = traj
        return True

    def update(self, t_ns, measured=None):
        """
        One controller update at ``t_ns``; return the effort written.

        ``measured`` (a :class:`Point` of positions and velocities) is the
        state the first sample of a new trajectory interpolates from
        (``state_current_``); default: the last desired state.  Its effort
        is the effort command interface's (J:629-633).
        """
        t = int(t_ns)
        if self._new is not None:
            self._traj, self._new = self._new, None
            self._first = True
        if self._traj is None:
            return self.command.copy()
        if self._first:
            self._first = False
            cur = measured if measured is not None else (
                self.desired if self.desired is not None
                else Point(np.zeros(self.dim), np.zeros(self.dim)))
            traj = self._traj
            vel = cur.velocities
            acc = cur.accelerations
            if vel is None and traj.velocities is not None:
                vel = np.zeros(self.dim)
            if acc is None and traj.accelerations is not None:
                acc = np.zeros(self.dim)
            self._before = Point(np.array(cur.positions, dtype=float), vel,
                                 acc, self.command.copy())
            self._before_ns = t
            self._start = traj.stamp_ns if traj.stamp_ns != 0 else t
        desired, _ = sample(self._traj, self._start, self._before_ns,
                            self._before, t, self.method)
        nxt, _ = sample(self._traj, self._start, self._before_ns,
                        self._before, t + self.period, self.method)
        if desired is None or nxt is None:
            return self.command.copy()
        self.desired = desired
        self.command = (nxt if self.lead else desired).effort.copy()
        return self.command.copy()


def hold_on_grid(update_ns, efforts, grid_ns):
    """
    Return the effort the hardware holds, on a time grid.

    ``efforts[n]`` (J,) is written at ``update_ns[n]`` and held until the
    next update; returns shape (J, len(grid_ns)); zero before the first.
    """
    update_ns = np.asarray(update_ns, dtype=np.int64)
    efforts = np.asarray(efforts, dtype=float)
    idx = np.searchsorted(update_ns, np.asarray(grid_ns, dtype=np.int64),
                          side='right') - 1
    out = np.zeros((efforts.shape[1], len(idx)))
    ok = idx >= 0
    out[:, ok] = efforts[idx[ok]].T
    return out


def run_loop_with_effort(setup, u_fine):
    """
    Run the offline closed loop with the feedforward on the fine grid.

    As :func:`.loop.run`, but ``u_ff`` is ``u_fine`` (J, K N), held over
    each fine step ``h`` instead of each period: the effort a JTC applies
    at its own rate (a multiple of h).  K still acts at ``Ts``.  With
    ``u_fine`` the ZOH u_ff repeated N times this equals :func:`.loop.run`.

    Returns
    -------
    e_fine : ndarray, shape (J, K N)

    """
    from .loop import fine_times
    from .plant import joint_plants
    if setup.options.delay or setup.actuation_delay:
        raise ConfigurationError('run_loop_with_effort models no delay')
    ts, n, kk = setup.ts, setup.substeps, setup.samples
    plants = joint_plants(setup.plant, setup.n_joints, ts / n, 1,
                          setup.options, setup.mass_scale,
                          setup.frequency_scale, setup.start)
    ctrl = setup.make_controller()
    ref = setup.reference
    r = ref.evaluate(np.arange(kk) * ts)[..., 0]
    r_fine = ref.evaluate(fine_times(ts, n, kk))[..., 0]
    u_fine = np.asarray(u_fine, dtype=float)
    y_fine = np.zeros_like(r_fine)
    for k in range(kk):
        u_fb = ctrl.step(r[:, k] - plants.measure())
        for i in range(n):
            y_fine[:, k * n + i] = plants.step(u_fb + u_fine[:, k * n + i])[
                :, 0]
    return r_fine - y_fine


def _sent_trajectory(setup, u_ff, spacing, ts_ns, hold_end_ns):
    """Return the setup's u_ff as the one trajectory sent (``spacing``)."""
    from . import loop
    states = np.transpose(loop.reference_samples(
        setup.reference, setup.ts, setup.samples + 1),
        (1, 0, 2))                                        # (K+1, J, 5)
    u = u_ff.T                                            # (K, J)
    if spacing == 'zoh':
        return zoh_points(states, u, ts_ns, hold_end_ns)
    if spacing == 'naive':
        return naive_points(states, u, ts_ns)
    raise ConfigurationError("spacing must be 'zoh' or 'naive'")


def _controller_updates(n_joints, dt, lead, traj, t0, updates):
    """
    Run a :class:`JtcModel` given ``traj`` at ``t0`` over ``updates``.

    Returns the effort it writes and its desired positions at each update,
    shape (len(updates), J).
    """
    model = JtcModel(n_joints, dt, lead=lead)
    if not model.receive(traj, t0):
        raise ConfigurationError(model.rejected[-1])
    efforts = np.empty((len(updates), n_joints))
    desired = np.empty_like(efforts)
    for i, t in enumerate(updates):
        efforts[i] = model.update(t)
        desired[i] = model.desired.positions
    return efforts, desired


def effort_study(setup, update_period_ns, spacing='zoh', lead=True,
                 stamp_offset_ns=0, phase_ns=0, hold_end_ns=1000,
                 method='mr', ideal=None):
    """
    Measure what one JTC configuration does to u_ff and to tracking.

    The setup's feedforward (``method``, physical theta) is sent to a
    :class:`JtcModel` as one trajectory (``spacing`` 'zoh':
    :func:`zoh_points`, 'naive': :func:`naive_points`), stamped ``T0 +
    stamp_offset_ns`` with ``T0 = 1000 Ts`` (a real stamp, not 0).  The
    controller updates at ``T0 + phase_ns + n dt``; the effort it writes is
    held until the next update (:func:`hold_on_grid`) and replaces the
    ZOH u_ff in the offline loop (:func:`run_loop_with_effort`; K of the
    setup at Ts, JTC's PID gains zero).  ``dt`` and ``phase_ns`` must be
    multiples of the fine step h.

    Returns
    -------
    dict
        ``du_rms``, ``du_max``: applied effort minus ZOH u_ff on the fine
        grid; ``u_rms``: RMS of u_ff; ``e_rms``: RMS tracking error;
        ``e_ideal``: the loop's with ZOH u_ff (``ideal``, if given, is
        that loop's :class:`.loop.LoopResult`); ``position_max``: largest
        |desired position - r(t - stamp_offset)| at the updates.

    """
    from . import loop
    ts, n, kk = setup.ts, setup.substeps, setup.samples
    ts_ns = int(round(ts * 1e9))
    h_ns = ts_ns // n
    dt = int(update_period_ns)
    if h_ns * n != ts_ns or dt % h_ns or int(phase_ns) % h_ns:
        raise ConfigurationError('update period and phase must be '
                                 'multiples of h = %d ns' % h_ns)
    res = ideal if ideal is not None else loop.run_method(setup, method)
    traj = _sent_trajectory(setup, res.u_ff, spacing, ts_ns, hold_end_ns)
    t0 = 1000 * ts_ns
    traj.stamp_ns = t0 + int(stamp_offset_ns)
    updates = np.arange(t0 + int(phase_ns), t0 + kk * ts_ns, dt)
    efforts, desired = _controller_updates(setup.n_joints, dt, lead, traj,
                                           t0, updates)
    grid = t0 + np.arange(kk * n) * h_ns
    held = hold_on_grid(updates, efforts, grid)
    du = held - np.repeat(res.u_ff, n, axis=1)
    e = run_loop_with_effort(setup, held)
    exact = setup.reference.evaluate(
        (updates - t0 - int(stamp_offset_ns)) * 1e-9)[..., 0].T
    return dict(du_rms=float(np.sqrt(np.mean(du ** 2))),
                du_max=float(np.abs(du).max()),
                u_rms=float(np.sqrt(np.mean(res.u_ff ** 2))),
                e_rms=float(np.sqrt(np.mean(e ** 2))),
                e_ideal=float(np.sqrt(np.mean(res.e_fine ** 2))),
                position_max=float(np.abs(desired - exact).max()))
