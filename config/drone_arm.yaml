# gauge_ros parameters for the bundled quadrotor frame with a two-joint arm (rotors rigid) (ROS 2 parameter YAML).
# Used by: gauge-ros launch sim --robot drone_arm   (and launch estimator --urdf drone_arm)
# Sections: /** applies to every node; <node>: to one node (sim, shape_estimator, gauge,
# planner, logger).  Override with --params FILE or --set NODE.PARAM=VALUE.
/**:
  ros__parameters:
    reference_frame: "base_link"        # link whose attitude is tracked ("" = URDF root link)
    diagnostics_period: 1.0        # s between /diagnostics reports
    expected_rate: 250.0          # Hz of the input (joint_states): /diagnostics warns below 225 Hz
    tf_rate: 50.0                  # Hz of /tf (links, world -> root, the sim's truth/ frames)

sim:
  ros__parameters:
    robot: drone_arm
    timestep: 0.0005               # RK4 step (s): core vs MuJoCo ~1e-5 deg at 1e-3 (docs/sim.md)
    gravity: [0.0, 0.0, 0.0]       # free floating
    publish_rate: 250.0            # joint_states / imu / sim/ground_truth (Hz); the gauge core is accurate at 250 Hz
    clock_rate: 100.0              # /clock (Hz): one callback per use_sim_time node per message
    base_angular_velocity: [0.0, 0.0, 0.0]
    real_time_factor: 1.0          # >1 faster than real time, 0 as fast as possible
    publish_clock: true
    servo_frequency: 20.0          # joint servo natural frequency (Hz)

shape_estimator:
  ros__parameters:
    publish_bodies: true

gauge:
  ros__parameters:
    use_imu: true                  # imu on (imu_mode below); false = off
    imu_mode: fuse                 # fuse: Kalman filter on attitude, L and gyro bias; latch: first imu sample sets L
    imu_rate: 250.0                # Hz of the imu (the sim publishes it with joint_states)
    gyro_noise_density: 1.0e-4     # rad/s/sqrt(Hz) (the sim's gyro is ideal)
    publish_gauge_state: true
    monitor_rate: 1.0              # Hz of the body-sum kinetic energy in gauge_state
    aux_rate: 50.0                 # gauge/omega, gauge/odometry, gauge_state (Hz); gauge/attitude every sample
