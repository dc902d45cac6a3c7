"""Plans on the plateau clock (planner step 7): re-timed paths, and a search refined for it.

The minimum-jerk clock peaks at 1.875 times its mean rate, so a path held back by a velocity
limit wastes almost half its time.  Where no path fits on it, the planner runs the paths it
found on a clock with a constant rate between short ramps, then searches again with loops
sized and refined for that clock.  Checked here: the clock itself (rest to rest, its
derivatives against finite differences), a Panda target that the minimum-jerk clock cannot
fit within the URDF velocity limits and the plateau clock can (velocities evaluated
independently on the trajectory, the honest sim's attitude at the end), monotonicity across
the switch of clocks, and a weak-servo hextilt target that only the second search plans."""

import math
import re

import numpy as np
import pytest
from helpers.honest_sim import run_in_honest_sim

from gauge_ros.errors import PlanningError
from gauge_ros.gauge import so3
from gauge_ros.model import PANDA_READY, FreeFloatingModel, resolve_robot
from gauge_ros.planning import plan_attitude, search
from gauge_ros.planning.path import PlateauClock, warp
from gauge_ros.planning.request import make_trajectory


@pytest.fixture(scope='module')
def panda():
    return FreeFloatingModel.from_urdf_file(resolve_robot('panda'))


@pytest.mark.parametrize('ramp', [0.1, 0.25, 0.5])
def test_plateau_clock_is_rest_to_rest(ramp):
    clock = PlateauClock(ramp)
    u = np.linspace(0.0, 1.0, 400001)
    s, ds, dds = clock(u)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-15)
    assert ds[0] == ds[-1] == 0.0 and dds[0] == 0.0 and abs(dds[-1]) == 0.0
    assert np.all(np.diff(s) >= 0.0)
    assert float(ds.max()) == pytest.approx(1.0 / (1.0 - ramp), rel=1e-12)
    h = u[1] - u[0]
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], ds[1:-1], atol=1e-8)
    np.testing.assert_allclose(np.gradient(ds, h)[1:-1], dds[1:-1], atol=1e-6 / ramp)
    # the third derivative is continuous: its steps between samples stay O(h), far below the
    # jump 6 c / ramp^2 that a cubic smoothstep would make at the junctions
    d3 = np.gradient(dds, h)
    c = 1.0 / (1.0 - ramp)
    assert float(np.max(np.abs(np.diff(d3[2:-2])))) < 1e-2 * 6.0 * c / ramp**2
    with pytest.raises(ValueError):
        PlateauClock(0.0)


def _velocity_ratio(m, traj):
    """max |qdot| / URDF velocity limit, evaluated on the trajectory itself."""
    t = np.linspace(0.0, traj.duration, 4001)
    _, V, _ = traj.evaluate(t)
    return float(np.max(np.abs(V) / m.velocity_limit))


def test_speed_bound_target_on_the_plateau_clock_and_the_stated_duration_plans(panda):
    """Panda from its ready pose, 20 deg of yaw: a velocity limit binds (panda_joint5's; the
    minimum-jerk clock alone needs 1.89 s).  At 1 s the refusal names the limit, the plateau
    clock and a duration; at that duration the planner returns a plateau-clock path within
    95 % of every velocity limit on the trajectory itself, while the same path on the
    minimum-jerk clock would need over 1.2x the limit.  Executed in the honest sim (servos
    clamped at the URDF effort, damping, friction), the base ends within 0.5 deg of the
    target."""
    m = panda
    R = so3.from_rpy(0.0, 0.0, math.radians(20.0))
    with pytest.raises(PlanningError) as info:
        plan_attitude(m, R, 1.0, start=PANDA_READY)
    msg = str(info.value)
    assert re.search(r'panda_joint\d: velocity limit', msg) and 'plateau' in msg, msg
    T_fit = float(re.search(r'shortest duration that fits: ([0-9.]+) s', msg)[1])
    assert 1.0 < T_fit < 1.9
    plan = plan_attitude(m, R, T_fit, start=PANDA_READY)
    assert isinstance(plan.path.clock, PlateauClock)
    assert plan.predicted_error < math.radians(1e-5)
    assert _velocity_ratio(m, plan.trajectory) <= 0.95 * (1 + 1e-3)
    assert plan.peak_velocity_ratio <= 0.95 + 1e-9 and plan.peak_effort_ratio <= 0.9 + 1e-9
    slow_clock = make_trajectory(m.joint_names, plan.path.with_clock(warp), T_fit, 200.0)
    assert _velocity_ratio(m, slow_clock) > 1.2
    err = run_in_honest_sim(m, plan)
    assert err <= 0.5, f'honest sim ends {err:.3f} deg from the target'


def _clocks_over_durations(panda, durations):
    """The clock of each plan of Panda's 20 deg yaw from the ready pose (None: refused); every
    plan is checked against the velocity and effort margins."""
    R = so3.from_rpy(0.0, 0.0, math.radians(20.0))
    clocks = []
    for T in durations:
        try:
            p = plan_attitude(panda, R, T, start=PANDA_READY)
        except PlanningError:
            clocks.append(None)
            continue
        assert p.peak_velocity_ratio <= 0.95 + 1e-9 and p.peak_effort_ratio <= 0.9 + 1e-9
        clocks.append(p.path.clock_name)
    return clocks


def test_monotone_across_the_switch_of_clocks(panda, monkeypatch):
    """Whatever plans at T plans at every longer T, whichever clock each plan runs on: refined
    on the plateau clock (REPLAN_CLOCK) and minimum jerk; and, with the plateau refinement
    switched off, paths found on minimum jerk and re-timed onto a plateau clock (step 5)."""
    durations = (1.0, 1.45, 1.5, 1.58, 1.6, 1.7, 2.0, 3.0)
    clocks = _clocks_over_durations(panda, durations)
    assert clocks[0] is None and all(c is not None for c in clocks[1:]), clocks
    assert {'plateau (ramp 0.15)', 'minimum jerk'} <= set(clocks[1:]), clocks
    monkeypatch.setattr(search, 'REPLAN_CLOCK', None)
    retimed = _clocks_over_durations(panda, durations)
    first = next(i for i, c in enumerate(retimed) if c is not None)
    assert durations[first] > 1.45, retimed  # the plateau refinement is what plans 1.45 s
    assert all(c is not None for c in retimed[first:]), retimed
    assert {'plateau (ramp 0.1)', 'minimum jerk'} <= set(retimed[first:]), retimed


def test_search_refined_on_the_plateau_clock_plans_a_weak_servo_target(monkeypatch):
    """hextilt (0.3 N m wrist servos, 0.1 N m friction), 20 deg about a skew axis in 6 s (a
    target of bench/plan_grid.py): the minimum-jerk search and the re-timing of its paths
    refuse it; the second search, whose loops are sized and refined for the plateau clock
    (REPLAN_CLOCK), plans it.  The servo torque, evaluated independently on the trajectory,
    stays within 90 % of every limit, and the honest sim ends within 6 % of the 20 deg: open
    loop, the hextilt's PD servos against 0.1 N m of friction miss by 1-15 % of the angle
    across bench/plan_grid.py's targets (median 3.5 %; this plan 4.9 %, the path planned
    before the guess's start stopped depending on rounding 1.4 %), which closed-loop
    reorient corrects (test_nodes_reorient_closed_loop.py)."""
    m = FreeFloatingModel.from_urdf_file(resolve_robot('hextilt'))
    axis = np.array([0.4559393266627619, 0.8729870494850291, -0.17324243658448926])
    R = so3.exp(axis / np.linalg.norm(axis) * math.radians(20.0))
    plan = plan_attitude(m, R, 6.0)
    assert plan.clock == search.REPLAN_CLOCK.name
    assert plan.predicted_error < math.radians(1e-5)
    t = np.linspace(0.0, 6.0, 2401)
    Q, V, A = plan.trajectory.evaluate(t)
    need = np.abs(m.inverse_dynamics(Q, V, A) + m.joint_damping * V) + m.joint_friction
    assert np.all(need <= 0.9 * m.effort_limit * (1 + 1e-3))
    err = run_in_honest_sim(m, plan)
    assert err <= 0.06 * 20.0, f'honest sim ends {err:.3f} deg from the target'
    monkeypatch.setattr(search, 'REPLAN_CLOCK', None)
    with pytest.raises(PlanningError):
        plan_attitude(m, R, 6.0)
