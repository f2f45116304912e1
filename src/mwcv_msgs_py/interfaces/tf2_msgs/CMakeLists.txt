cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# The TFMessage of upstream tf2_msgs (geometry2, Jazzy), byte for byte the same .msg, so that the
# RIHS01 type hash equals the one of every other ROS 2 tool (RViz, tf2, rosbags). Only the
# message /tf and /tf_static need; upstream's TF2Error, FrameGraph and LookupTransform are left
# out (they do not enter TFMessage's hash). Built without colcon by
# `python -m mwcv_msgs_py.build_interfaces` (see that module).

if(NOT CMAKE_C_STANDARD)
  set(CMAKE_C_STANDARD 99)
endif()
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
