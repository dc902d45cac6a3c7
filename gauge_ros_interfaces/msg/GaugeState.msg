# Output of the gauge node: gauge potential, predicted rotation and monitors.
# Conventions (paper eq. numbers in gauge_ros/gauge/__init__.py):
#   x^j = R s^j, R = attitude of the reference frame in the inertial frame,
#   dR/dt = R [omega]x (omega in the reference frame),
#   omega = (I^S)^-1 R^T L - Omega, Omega = (I^S)^-1 L^S = A(q) qdot.
std_msgs/Header header
string reference_frame

geometry_msgs/Vector3 omega_gauge        # Omega, reference frame (rad/s)
geometry_msgs/Vector3 angular_velocity   # predicted omega, reference frame (rad/s)
geometry_msgs/Quaternion attitude        # predicted R (reference frame in the inertial frame)
geometry_msgs/Vector3 angular_momentum   # L, inertial frame (kg m^2/s)

float64 conserved_quantity     # (M^S + L^S).(M^S + L^S) = |L|^2 without torque (kg^2 m^4/s^2)
float64 kinetic_energy         # total kinetic energy about the CoM (J)
float64 kinetic_rotational     # 1/2 omega.I^S omega (J)
float64 kinetic_cross          # omega.L^S (J)
float64 kinetic_shape          # 1/2 sum m sdot.sdot (+ body spins) (J)
float64 inertia_condition      # condition number of I^S

string[] joint_names           # columns of the connection
float64[] connection           # A(q), 3 x n, row-major: Omega = A qdot

# IMU fusion (gauge parameter imu_mode: fuse); zeros with latch / off
float64[3] gyro_bias                       # estimated gyro bias, IMU axes (rad/s)
float64[9] angular_momentum_covariance     # covariance of L, inertial frame, row-major ((kg m^2/s)^2)
