# Building an upstream ROS interface package into a venv of ROS 2 wheels from PyPI
# (pip install ./interfaces/<pkg>, scikit-build-core); see ../shared/notes/ros2-from-pip.md.
# The same two fixes as gauge_ros_interfaces/CMakeLists.txt, shared by the packages under
# interfaces/.  These packages are never built by colcon (COLCON_IGNORE): on a real ROS 2
# install the released tf2_msgs / control_msgs are used instead.

# 1. Find the wheels' ament prefix (<venv>, four parents up from the ament_package module) and
#    put it on CMAKE_PREFIX_PATH and AMENT_PREFIX_PATH; this also works in pip's isolated build
#    environment.  Call before the first find_package().
macro(ros_wheels_find_prefix)
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
  execute_process(
    COMMAND "${Python3_EXECUTABLE}" -c
      "import ament_package, pathlib; print(pathlib.Path(ament_package.__file__).resolve().parents[4])"
    OUTPUT_VARIABLE _ros_wheels_prefix OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE _ros_wheels_rc ERROR_QUIET)
  if(NOT _ros_wheels_rc EQUAL 0 OR NOT EXISTS "${_ros_wheels_prefix}/share")
    message(FATAL_ERROR "${PROJECT_NAME}: no ROS 2 wheels (ament_package) in ${Python3_EXECUTABLE}")
  endif()
  message(STATUS "${PROJECT_NAME}: ROS wheels prefix ${_ros_wheels_prefix}")
  list(APPEND CMAKE_PREFIX_PATH "${_ros_wheels_prefix}")
  set(ENV{AMENT_PREFIX_PATH} "${_ros_wheels_prefix}")
endmacro()

# 2. The wheels' exported *__rosidl_generator_py targets carry include dirs of the machine that
#    built them (/opt/python/...); replace those that do not exist here with this interpreter's
#    Python and NumPy headers.  Call after rosidl_generate_interfaces().
macro(ros_wheels_fix_imported_includes)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  get_property(_ros_wheels_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_t IN LISTS _ros_wheels_imported)
    get_target_property(_inc ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(_inc)
      set(_kept "")
      set(_missing FALSE)
      foreach(_d IN LISTS _inc)
        if(NOT _d MATCHES "\\$<" AND NOT EXISTS "${_d}")
          set(_missing TRUE)
        else()
          list(APPEND _kept "${_d}")
        endif()
      endforeach()
      if(_missing)
        list(APPEND _kept ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
        set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
      endif()
    endif()
  endforeach()
endmacro()
