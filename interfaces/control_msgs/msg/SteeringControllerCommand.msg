std_msgs/Header header
float64 steering_angle  # in rad
float64 linear_velocity # in m/s
