# gauge_ros parameters for example-robot-data's Solo12 quadruped (12 joints, base_link) (ROS 2 parameter YAML).
# Used by: gauge-ros launch sim --robot solo12   (and launch estimator --urdf solo12)
# Sections: /** applies to every node; <node>: to one node (sim, shape_estimator, gauge,
# planner, logger).  Override with --params FILE or --set NODE.PARAM=VALUE.
/**:
  ros__parameters:
    reference_frame: "base_link"        # link whose attitude is tracked ("" = URDF root link)
    diagnostics_period: 1.0        # s between /diagnostics reports
    expected_rate: 500.0          # Hz of the input (joint_states): /diagnostics warns below 450 Hz
    tf_rate: 50.0                  # Hz of /tf (links, world -> root, the sim's truth/ frames)

sim:
  ros__parameters:
    robot: solo12
    timestep: 0.0002               # RK4 step (s)
    gravity: [0.0, 0.0, 0.0]       # free floating
    publish_rate: 500.0            # joint_states / imu / sim/ground_truth (Hz)
    base_angular_velocity: [0.0, 0.0, 0.0]
    real_time_factor: 1.0          # >1 faster than real time, 0 as fast as possible
    publish_clock: true
    servo_frequency: 20.0          # joint servo natural frequency (Hz)
    controller_name: joint_trajectory_controller   # serves <name>/follow_joint_trajectory
    payload: ""                    # 'LINK,MASS,X,Y,Z': a point mass only the sim knows of

shape_estimator:
  ros__parameters:
    publish_bodies: true

gauge:
  ros__parameters:
    use_imu: true                  # imu on (imu_mode below); false = off
    imu_mode: fuse                 # fuse: Kalman filter on attitude, L and gyro bias; latch: first imu sample sets L
    imu_rate: 500.0                # Hz of the imu (the sim publishes it with joint_states)
    gyro_noise_density: 1.0e-4     # rad/s/sqrt(Hz) (the sim's gyro is ideal)
    publish_gauge_state: true
    monitor_rate: 1.0              # Hz of the body-sum kinetic energy in gauge_state

planner:
  ros__parameters:
    execution: topic               # topic (joint_trajectory) | action (FollowJointTrajectory)
    controllers: [joint_trajectory_controller]   # controller_joints.<name>: unset = all joints
    max_corrections: 10            # closed-loop reorient: at most this many corrections (0 = open loop)
    tolerance: 0.2                 # deg: corrections stop within this (estimated) error
    measure: attitude              # rotation so far from gauge/attitude | imu (the gyro integrated)
