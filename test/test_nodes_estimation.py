"""The pure estimation core behind the live nodes (gauge_ros.estimation, no ROS).

* JointStateMapper reads a JointState exactly as the model's own
  ``FreeFloatingModel.joint_state_to_q`` does (one mapping: model.joints.match_joint_names),
  keeps the last value of joints a message leaves out, and names each bad sample's kind;
* StampGuard: increasing int-nanosecond stamps, a zero stamp takes the clock;
* VelocityFallback: the backward difference (q_k - q_{k-1}) / dt, checked by hand.
"""

import math

import numpy as np
import pytest

from gauge_ros.errors import BadInputError, DegenerateInertiaError, UnknownJointError
from gauge_ros.estimation.cleaning import (
    BadSample,
    StampGuard,
    VelocityFallback,
    error_kind,
    one_line,
)
from gauge_ros.estimation.joints import JointStateMapper, unknown_joint_warning
from gauge_ros.model import FreeFloatingModel


@pytest.fixture(scope='module')
def solo():
    # example-robot-data is pinned (requirements-test.txt): a failure to load is a failure
    return FreeFloatingModel.from_robot('solo12', ignore_joints=['gripper'])


def test_mapper_agrees_with_the_model_on_any_layout(solo):
    rng = np.random.default_rng(3)
    mapper = JointStateMapper(solo)
    names = list(solo.joint_names)
    for _ in range(5):
        order = rng.permutation(len(names))
        layout = [names[i] for i in order] + ['gripper']
        pos = rng.uniform(-0.5, 0.5, len(layout))
        vel = rng.uniform(-1.0, 1.0, len(layout))
        q, qdot = mapper.map(layout, pos, vel)
        q_ref, qdot_ref = solo.joint_state_to_q(layout, pos, vel)
        assert np.array_equal(q, q_ref) and np.array_equal(qdot, qdot_ref)
    assert len(mapper._cache) == 5  # one gather plan per message layout


def test_mapper_keeps_the_last_value_of_joints_left_out(solo):
    mapper = JointStateMapper(solo)
    names = list(solo.joint_names)
    q_all = np.linspace(-0.3, 0.3, len(names))
    mapper.map(names, q_all)
    q, qdot = mapper.map(names[:3], [1.0, 2.0, 3.0])
    assert np.array_equal(q[:3], [1.0, 2.0, 3.0]) and np.array_equal(q[3:], q_all[3:])
    assert qdot is None  # no velocities in the message
    q, qdot = mapper.map(names[:3], [1.0, 2.0, 3.0], [])  # ROS: empty list = not given
    assert qdot is None


@pytest.mark.parametrize(
    'names, pos, vel, kind, needle',
    [
        (['FL_HAA', 'nope'], [0.0, 0.0], None, 'unknown_joint', "['nope']"),
        (['FL_HAA', 'FL_HAA'], [0.0, 0.0], None, 'length_mismatch', 'repeat'),
        (['FL_HAA', 'FL_HFE'], [0.0], None, 'length_mismatch', '2 names but 1 positions'),
        (['FL_HAA', 'FL_HFE'], [0.0, 0.0], [0.0], 'length_mismatch', '2 names but 1 velocities'),
        (['FL_HAA', 'FL_HFE'], [math.nan, 0.0], None, 'nan', "['FL_HAA']"),
        (['FL_HAA', 'FL_HFE'], [0.0, 0.0], [0.0, math.inf], 'nan', "velocities for ['FL_HFE']"),
    ],
)
def test_mapper_names_each_bad_sample_kind(solo, names, pos, vel, kind, needle):
    mapper = JointStateMapper(solo, strict=True)
    q_before = mapper.q.copy()
    with pytest.raises(BadSample) as info:
        mapper.map(names, pos, vel)
    assert info.value.kind == kind and needle in str(info.value), str(info.value)
    assert error_kind(info.value) == kind
    assert np.array_equal(mapper.q, q_before)  # a bad sample changes nothing


def test_mapper_ignores_unknown_joints_unless_strict(solo):
    """Names the URDF lacks: skipped and the sample used (robot_state_publisher's policy), one
    warning per new name; strict=True refuses the message; no model joint at all is bad."""
    warned = []
    mapper = JointStateMapper(solo, on_unknown=warned.append)
    names = list(solo.joint_names)
    pos = np.linspace(-0.3, 0.3, len(names))
    layout = names[:6] + ['wheel'] + names[6:] + ['lidar_spin']
    values = np.concatenate([pos[:6], [7.0], pos[6:], [8.0]])
    for _ in range(3):
        q, qdot = mapper.map(layout, values, values * 2)
        assert np.array_equal(q, pos) and np.array_equal(qdot, 2 * pos)
    assert warned == ['wheel', 'lidar_spin']  # once per new name, message order
    assert mapper.ignored == 3 and mapper.last_ignored == 2
    mapper.map(names, pos)
    assert mapper.last_ignored == 0 and mapper.ignored == 3
    mapper.map(['wheel', names[0]], [1.0, 0.5])  # a new layout with a known name: no new warning
    assert warned == ['wheel', 'lidar_spin'] and mapper.q[0] == 0.5
    with pytest.raises(BadSample) as info:  # nothing of the model in it: nothing to use
        mapper.map(['wheel', 'other'], [1.0, 2.0])
    assert info.value.kind == 'unknown_joint' and 'no joint of the model' in str(info.value)
    assert "joint 'wheel' in joint_states is not in the robot model: ignored" in (
        unknown_joint_warning('wheel')
    )
    assert '\n' not in unknown_joint_warning('wheel')

    strict = JointStateMapper(solo, strict=True)
    with pytest.raises(BadSample) as info:
        strict.map(layout, values)
    assert info.value.kind == 'unknown_joint' and "['wheel', 'lidar_spin']" in str(info.value)


def test_stamp_guard_and_velocity_fallback():
    guard = StampGuard(lambda: 5_000_000_000)
    assert guard.check(0) == 5_000_000_000  # unset stamp: the clock
    guard.accept(guard.check(1_000))
    with pytest.raises(BadSample) as info:
        guard.check(1_000)
    assert info.value.kind == 'stamp_repeated'
    with pytest.raises(BadSample) as info:
        guard.check(999)
    assert info.value.kind == 'stamp_backwards'
    assert guard.check(1_001) == 1_001
    guard.reset()
    assert guard.check(5) == 5

    fallback = VelocityFallback()
    q0, q1 = np.array([0.0, 1.0]), np.array([0.01, 0.98])
    assert np.array_equal(fallback(1_000_000_000, q0, None), [0.0, 0.0])  # no previous sample
    assert np.allclose(fallback(1_010_000_000, q1, None), [1.0, -2.0], rtol=1e-12)
    given = np.array([3.0, 4.0])
    assert fallback(1_020_000_000, q1, given) is given  # measured velocities win


def test_error_kinds_and_one_line():
    assert error_kind(DegenerateInertiaError('x')) == 'degenerate_inertia'
    assert error_kind(UnknownJointError('x')) == 'unknown_joint'
    assert error_kind(BadInputError('x')) == 'bad_input'
    assert error_kind(RuntimeError('x')) == 'error'
    assert one_line(ValueError('first\nsecond')) == 'ValueError: first'
    assert one_line(ValueError()) == 'ValueError'
