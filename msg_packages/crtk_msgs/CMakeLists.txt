# crtk_msgs 1.3.0's messages and services (msg/, srv/: upstream's, MIT, see LICENSE) built with the
# ROS 2 Jazzy interface generators alone: upstream's CMakeLists also finds rclcpp, which the
# messages do not need. scripts/build-crtk-msgs.sh configures and installs it.
cmake_minimum_required(VERSION 3.16)
project(crtk_msgs VERSION 1.3.0)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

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
