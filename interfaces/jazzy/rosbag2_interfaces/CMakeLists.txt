cmake_minimum_required(VERSION 3.8)
project(rosbag2_interfaces)

# Upstream rosbag2_interfaces (ros2/rosbag2 0.26.10, the jazzy release; see README.md), built
# only into a venv of ROS 2 jazzy wheels by `pip install ./interfaces/jazzy/rosbag2_interfaces`
# (make venv ROS_DISTRO=jazzy).  The interface list and DEPENDENCIES are upstream's, all of them; left out: ADD_LINTER_TESTS and
# the BUILD_TESTING block (neither changes the generated types).  colcon never builds this
# copy (COLCON_IGNORE).

if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
endif()

include("${CMAKE_CURRENT_LIST_DIR}/../../cmake/ros_wheels.cmake")
ros_wheels_find_prefix()

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ReadSplitEvent.msg"
  "msg/WriteSplitEvent.msg"
  "srv/Burst.srv"
  "srv/GetRate.srv"
  "srv/IsDiscoveryRunning.srv"
  "srv/IsPaused.srv"
  "srv/Pause.srv"
  "srv/Play.srv"
  "srv/PlayNext.srv"
  "srv/Record.srv"
  "srv/Resume.srv"
  "srv/Seek.srv"
  "srv/SetRate.srv"
  "srv/Snapshot.srv"
  "srv/SplitBagfile.srv"
  "srv/StartDiscovery.srv"
  "srv/Stop.srv"
  "srv/StopDiscovery.srv"
  "srv/TogglePaused.srv"
  DEPENDENCIES builtin_interfaces
)

ros_wheels_fix_imported_includes()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
