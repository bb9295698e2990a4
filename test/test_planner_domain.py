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
The planner's whole domain (test/planner_domain.py): a seeded subset.

Distance and bounds log-uniform over 1e-12 .. 1e12 (every ratio), some
plans quantised; goals from rest and preempting ones against random
bounds.  Each plan keeps every bound and ends at rest at the distance, or
is refused with a clear ConfigurationError (GoalRejected for a goal);
nothing else.  The full sweep of 1e5 cases of each is
``bench/bench_planner_domain.py`` (bench/results/planner-domain.json).
Then one regression test per bug the sweep found, with its exact case.
"""

import collections
import math

import numpy as np
import planner_domain as pd
import pytest

from ff_snap_ros.core import goals as gl
from ff_snap_ros.core import trajectory as tr
from ff_snap_ros.core.errors import ConfigurationError, GoalRejected


def test_random_plans_keep_every_bound_or_are_refused():
    rng = np.random.default_rng(2026)
    seen = collections.Counter()
    for _ in range(5000):
        p, bounds, ts = pd.random_case(rng)
        kind, what, _ = pd.plan_case(p, bounds, ts)
        seen[kind if kind == 'refused' else what] += 1
    # Every structure occurs; a refusal is the rare quantised case whose
    # snap level leaves the float range (none in this sample).
    assert {'15-segment', 'free', 'touch'} <= set(seen), seen
    assert seen['refused'] <= 5, seen


def test_random_goals_keep_every_bound_or_are_rejected():
    rng = np.random.default_rng(2027)
    seen = collections.Counter()
    for _ in range(2000):
        kind, what, _ = pd.goal_run(pd.random_goal_case(rng))
        seen[what if kind == 'planned' else 'rejected'] += 1
    assert {'rest', 'immediate', 'headroom', 'deferred', 'after',
            'stop'} <= set(seen), seen


def test_magnitudes_beyond_the_domain_are_refused_cleanly():
    """1e-300 .. 1e300: a plan in the domain, a ConfigurationError beyond."""
    rng = np.random.default_rng(5)
    old, pd.DECADES = pd.DECADES, (-300.0, 300.0)
    try:
        for _ in range(1000):
            p, bounds, ts = pd.random_case(rng)
            kind, what, _ = pd.plan_case(p, bounds, ts)
            inside = all(tr.DOMAIN[0] <= abs(x) <= tr.DOMAIN[1]
                         for x in (p,) + bounds + ((ts,) if ts else ()))
            assert kind == 'planned' or not inside or 'no plan' in what
    finally:
        pd.DECADES = old
    for bad in (5e-324, 1e-300, 1e300, 1.7e308):
        for k in range(5):
            args = [0.1, 0.5, 20.0, 2000.0, 4e5]
            args[k] = bad
            name = ('distance', 'v', 'a', 'j', 'd')[k]
            with pytest.raises(ConfigurationError,
                               match='no plan for %s = ' % name):
                tr.plan(*args)
        with pytest.raises(ConfigurationError, match='no plan for d'):
            tr.stop((0.1, 0.0, 0.0), 0.5, 20.0, 2000.0, bad)


@pytest.mark.parametrize('p, bounds', [
    (-82658017.0793658, (6076.493825744114, 24387.86535637759,
                         48063788.961604945, 0.019308551869656305)),
    (53873589898.07892, (162468544.71762568, 718045.9660532443,
                         32804221.877744574, 48232191.930160865)),
    (-1.0579190470742987e-09, (0.009203451100972015, 10858.718753407134,
                               1710643768.3579032, 989173968667.1162)),
    (-1082285084.8036025, (25423.457968551087, 13.5983248258386,
                           31.567723648775036, 9841.157877114993)),
])
def test_within_half_a_percent_of_the_lp_optimum(p, bounds):
    """Domain cases (seeded sweep) where the independent LP is solvable."""
    prof = tr.plan(p, *bounds)
    pd.check_profile(prof, p, bounds)
    gap = pd.lp_gap(p, bounds, prof)
    assert gap is not None and gap <= pd.LP_TOLERANCE, gap


# -- regressions: the sweep's findings, each with its exact case -----------

def test_rounding_level_jerk_plateau_does_not_exhaust_the_root_finder():
    """
    t1 set by the distance: dist2(0) = 0 but rounding, then brentq.

    The jerk plateau's root was sought on [0, 1e13 t1] for a root at
    rounding level: 'Failed to converge after 100 iterations'.
    """
    p, bounds = 4.659742185537466e-06, (8024148423.171437,
                                        2.3106133921325456,
                                        1.9427515792614104e-05,
                                        1.531840897308545e-08)
    assert pd.plan_case(p, bounds)[:2] == ('planned', 'free')
    t1, t2, _, _ = tr._phases(p, *bounds)
    assert t1 == (p / (8 * bounds[3])) ** 0.25 and t2 == 0.0


def test_a_phase_1e12_times_shorter_than_the_move_is_kept():
    """
    t1 = j/d = 6.4e-13 s against a 72 s move: it was cleaned away.

    Phases below 1e-12 of the whole move counted as rounding, so the
    snap ramps vanished and the '15-segment' profile did not move at all
    (then jumped to p at its end).  Now each phase is cleaned against the
    phases it is computed from; t1 never.
    """
    p, bounds = 1.8997271171170591e-06, (1.4581004430994124e-05,
                                         34787063.84545707,
                                         1.606876913828717e-10,
                                         252.58794708165092)
    assert pd.plan_case(p, bounds)[:2] == ('planned', '15-segment')
    prof = tr.plan(p, *bounds)
    assert prof.phases[0] == bounds[2] / bounds[3]
    assert prof.evaluate(prof.duration * (1 - 1e-9))[0] == pytest.approx(p)


@pytest.mark.parametrize('p, bounds', [
    (8.1747445526332e-08, (6.579623663816484e-12, 31394547.974303592,
                           622.6695756793565, 12511916363.072475)),
    (-0.31421806900427607, (6.819208216056393e-09, 426433.81314262864,
                            5.347225239218231e-10, 0.002451752189971759)),
    (2861044142.9619546, (0.004236523280988854, 3.0807718653350622e-06,
                          0.0014898820110601846, 6731.214159243653)),
])
def test_a_long_cruise_is_at_exactly_zero_acceleration(p, bounds):
    """
    A cruise 1e10 times its ramps integrated their rounding.

    The acceleration left at the cruise (1e-16 of the peak) grew over it
    into the velocity: 1.3e-5 over the bound, a reversal of 2e-7 of the
    bound, or an end 1e-5 off.  A cruise now starts at zero acceleration.
    """
    assert pd.plan_case(p, bounds)[:2] == ('planned', '15-segment')
    prof = tr.plan(p, *bounds)
    cruise = int(np.argmax(prof.durations))
    assert prof._coef[cruise, 2:] .tolist() == [0.0, 0.0, 0.0]


def test_a_phase_far_below_a_sample_is_one_sample_not_none():
    """
    Quantised: t1 = 7e-10 s, ts = 8.3 s; ceil(t1 / ts - 1e-9) was 0.

    The phase was dropped and the profile did not move (its snap p / f
    became 0).  A phase > 0 is now at least one sample.
    """
    p, bounds, ts = 1.8737523761770333e-11, (131.53330739053055,
                                             1.4923558258437428e-08,
                                             2678713.6576060615,
                                             31852596010.910076), \
        8.29691467503483
    assert pd.plan_case(p, bounds, ts)[0] == 'planned'
    assert tr._samples(1e-30, ts) == ts and tr._samples(0.0, ts) == 0.0
    assert tr._samples(3 * ts * (1 + 1e-15), ts) == 3 * ts


def test_a_root_on_a_bracket_over_hundreds_of_decades():
    """
    The 'free' family's root near 0 in [0, 1e90]: Brent ran out of steps.

    Where brentq does not converge in its 200 iterations, the bracket is
    first narrowed by its exponent (_octave); the same root where it
    converges (the recorded sweep's durations are unchanged).
    """
    p, bounds = 9.76136258778094e-14, (6.874460990042366e+94,
                                       3.4317972485743656e+79,
                                       7.017905594469584e+68,
                                       3.026445565356048e-22)
    assert pd.plan_case(p, bounds)[:2] == ('planned', 'free')
    f = lambda x: x - 1e-80                              # noqa: E731
    lo, hi = tr._octave(f, 0.0, 1e90)
    assert lo <= 1e-80 <= hi <= 2 * lo
    assert tr._root(f, 0.0, 1e90) == pytest.approx(1e-80, rel=1e-15)
    # A bracket beyond the float range ends in bounded steps, refused.
    with pytest.raises((ValueError, RuntimeError)):
        tr._root(f, 0.0, math.inf)


def test_a_peak_acceleration_whose_ramps_underflow_moves_nothing():
    """
    Brent tries peaks near 0, where apk * d underflows: ZeroDivisionError.

    Below the smallest normal float such a half is taken as not moving.
    """
    p, bounds = -1.2894368521042024e-79, (1.083677894764874e-98,
                                          4.653339459766993e+97,
                                          4.271308262768464e-96,
                                          6.100472086694952e-58)
    assert pd.plan_case(p, bounds)[0] == 'planned'
    assert tr._free_half(1e-300, 1.0, 1.0, 1e-20) == []
    assert tr._touch_end(1e-300, 0.5, 1.0, 1.0, 1e-20) == (0.0, 0.0)


def test_samples_too_long_for_the_move_are_refused():
    """A snap level p / f outside the float range: refused, not a rest."""
    p, bounds, ts = 2.559784953064938e-38, (1.8106682644562822e+76,
                                            1.2570415531292319e-87,
                                            2.143010910770137e+73,
                                            3.577039083285821e+65), \
        8.769366481672497e+78
    kind, why, _ = pd.plan_case(p, bounds, ts)
    assert kind == 'refused' and 'no plan for ts' in why, why


def test_bounds_beyond_the_float_range_do_not_hang():
    """A v of 2e238: the exponent bisection looped on hi = inf; refused now."""
    p, bounds = -1.1409850730689828e+75, (2.1295144028473246e+238,
                                          2.578779131769612e+165,
                                          1.331416682637247e-165,
                                          1.2582616111746996e-120)
    kind, why, _ = pd.plan_case(p, bounds)
    assert kind == 'refused' and 'no plan for v' in why


def _goal(case):
    return {k: (np.array(v, dtype=float) if isinstance(v, list) else v)
            for k, v in case.items()}


def test_a_goal_the_time_base_cannot_resolve_is_rejected():
    """
    a/j = 2.4e-15 s at t = 6e10 s (ulp 7.6e-6 s): pieces overlapped.

    The 'after' move (not checked: always feasible) read 24 times the
    velocity bound.  Such a motion is now refused where it is built
    (trajectory.check_time_base), so the goal is rejected with the
    reason.
    """
    case = _goal({'bounds': (1.4903278339270232e-12, 4.601745112147761e-08,
                             19368435.922413226, 5938.407095626482),
                  'first': [[0.08820226764273344, -0.02780731248812516,
                             0.009329274165758919]],
                  'targets': [[math.nan, math.nan, 0.09600024080980182]],
                  'switch': 0.7007902252970549, 'earliest': [0.0],
                  'pick': 0.5114708970341958})
    kind, why, _ = pd.goal_run(case)
    assert kind == 'rejected' and 'time base cannot resolve' in why, why
    with pytest.raises(ConfigurationError, match='a/j = 1e-15 s'):
        tr.check_time_base((1.0, 1.0, 1e15, 1.0), 1.0)
    tr.check_time_base((1.0, 1.0, 1e15, 1.0), 1e-3)


def test_a_later_point_the_time_base_cannot_place_is_a_rejection():
    """
    The second point's layer, built after the planning: not a crash.

    Its ConfigurationError left plan_goal as such (a node catches
    GoalRejected only); it is now a GoalRejected with the reason.
    """
    case = _goal({'bounds': (5181861.001463324, 4.345547275544836e-11,
                             0.044617894708353575, 731294.8231052762),
                  'first': [[1.3576025691977073e-05, -3.099949021164835e-06,
                             -1.736605724793268e-05]],
                  'targets': [[0.08527334781426796, 0.1455458770139654,
                               0.07095018477480712],
                              [math.nan, 0.11473103621858052, math.nan]],
                  'switch': 0.35624654946339357, 'earliest': [0.0, 0.0],
                  'pick': 0.0023061993011781468})
    kind, why, _ = pd.goal_run(case)
    assert kind == 'rejected' and 'points after the first' in why, why
    with pytest.raises(GoalRejected):
        first = gl.plan_goal(pd._hold(3), gl.Goal(case['first'], [0.0]),
                             0.0, case['bounds'])
        gl.plan_goal(first.reference, gl.Goal(case['targets'], [0.0, 0.0]),
                     pd._switch_instant(case, first), case['bounds'])
