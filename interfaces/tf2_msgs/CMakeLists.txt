cmake_minimum_required(VERSION 3.20)
project(tf2_msgs)

# Upstream tf2_msgs (ros2/geometry2, kilted, 0.41.7; see README.md), built only into a venv of
# ROS 2 wheels by `pip install ./interfaces/tf2_msgs`.  The interface list and DEPENDENCIES are
# upstream's; left out: ADD_LINTER_TESTS and the ros1_bridge mapping rule (neither changes the
# generated types).  colcon never builds this copy (COLCON_IGNORE).

if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
endif()

include("${CMAKE_CURRENT_LIST_DIR}/../cmake/ros_wheels.cmake")
ros_wheels_find_prefix()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  "srv/FrameGraph.srv"
  "action/LookupTransform.action"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ros_wheels_fix_imported_includes()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
