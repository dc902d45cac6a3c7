# This message represents a wrench (force and torque) expressed in a specific reference frame.

# The reference frame in which the wrench is expressed.
string frame_id

# The wrench applied.
geometry_msgs/Wrench wrench
