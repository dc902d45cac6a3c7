"""Estimation core shared by the live nodes and offline replay (pure: numpy, no rclpy).

* :mod:`~gauge_ros.estimation.cleaning` -- bad-sample checks: :class:`BadSample` (a counted,
  named kind), :class:`StampGuard` (stamps must increase, int nanoseconds),
  :class:`VelocityFallback` (qdot from positions), :func:`error_kind` / :func:`one_line`
  (how an exception met while processing a sample is counted and reported);
* :mod:`~gauge_ros.estimation.joints` -- :class:`JointStateMapper`: a JointState's names,
  positions and velocities onto the model's shape coordinates ``q`` (paper eq. (1)
  ``x = R s``: q parametrises the shape ``s``), built on
  :func:`gauge_ros.model.joints.match_joint_names`;
* :mod:`~gauge_ros.estimation.stream` -- :class:`JointStateStream`: the gauge node's joint_states
  path (stamp guard, mapper, velocity fallback, centroidal map, ``AttitudeIntegrator.push``),
  shared with ``replay --midpoints causal`` so live and offline agree to rounding;
* :mod:`~gauge_ros.estimation.imu_stream` -- :class:`ImuStage`: the gauge node's imu latch and
  fusion rules over joint and imu samples in arrival order, shared with
  ``replay --midpoints causal --imu fuse|latch``;
* :mod:`~gauge_ros.estimation.fusion` -- :class:`GyroFusion`, an error-state Kalman filter on
  SO(3) (attitude, inertial L, gyro bias) with the gauge prediction of eq. (31) as its process
  model; :func:`imu_rotation` (IMU mounted on another link, from the URDF's fixed joints);
* :mod:`~gauge_ros.estimation.velocity` -- local polynomial fit of qdot on non-uniform stamps;
* :mod:`~gauge_ros.estimation.gaps` -- :class:`ShapePathIntegrator` (attitude along the shape
  path across gaps), :class:`GapMonitor`;
* :mod:`~gauge_ros.estimation.calibration` -- payload or link inertial parameters from
  momentum conservation (momentum is linear in them).
"""
