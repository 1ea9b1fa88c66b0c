# crtk_msgs 1.3.0's messages and services (msg/, srv/: upstream's, MIT, see LICENSE) built with the
# ROS 2 Jazzy interface generators alone: upstream's CMakeLists also finds rclcpp, which the
# messages do not need. scripts/build-crtk-msgs.sh configures and installs it.
#
# Only what rclpy needs is generated and compiled: the C structures, the C type supports (the
# dispatch, introspection, Fast DDS) and the Python bindings; no C++ headers or type supports,
# which took most of the build.
cmake_minimum_required(VERSION 3.16)
project(crtk_msgs VERSION 1.3.0)

find_package(ament_cmake REQUIRED)
find_package(rosidl_cmake REQUIRED)  # rosidl_generate_interfaces
# in this order: each generator's extension needs the targets of those before it
find_package(rosidl_generator_c REQUIRED)
find_package(rosidl_typesupport_c REQUIRED)  # and the C type supports it finds: introspection, Fast DDS
find_package(rosidl_generator_py REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
# The dependencies' CMake configs find the C++ generators too, which then register themselves:
# leave them out of rosidl_generate_interfaces.
list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE REGEX "^rosidl_[a-z_]+_cpp:")

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/OperatingState.msg
  msg/StringStamped.msg
  msg/CartesianImpedanceHalfPlaneGains.msg
  msg/CartesianImpedance.msg
  msg/CartesianState.msg
  msg/SetpointMode.msg
  msg/CartesianServo.msg
  msg/JointServo.msg
  srv/TriggerOperatingState.srv
  srv/QueryForwardKinematics.srv
  srv/QueryInverseKinematics.srv
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
