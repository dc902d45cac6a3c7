"""Estimation core shared by the live nodes and offline replay (pure: numpy, no rclpy).

* :mod:`~gauge_ros.estimation.cleaning` -- bad-sample checks: :class:`BadSample` (a counted,
  named kind), :class:`StampGuard` (stamps must increase, int nanoseconds),
  :class:`VelocityFallback` (qdot from positions), :func:`error_kind` / :func:`one_line`
  (how an exception met while processing a sample is counted and reported);
* :mod:`~gauge_ros.estimation.joints` -- :class:`JointStateMapper`: a JointState's names,
  positions and velocities onto the model's shape coordinates ``q`` (paper eq. (1)
  ``x = R s``: q parametrises the shape ``s``), built on
  :func:`gauge_ros.model.joints.match_joint_names`.
"""
