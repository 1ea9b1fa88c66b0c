<?xml version="1.0"?>
<package format="3">
  <!-- crtk_msgs 1.3.0 (collaborative-robotics/crtk_msgs, MIT: see LICENSE): its message and service
       definitions unchanged, with build files for the ROS 2 Jazzy generators alone (upstream's
       CMakeLists also needs rclcpp, which these messages do not use), and of those only the C and
       Python ones rclpy needs. -->
  <name>crtk_msgs</name>
  <version>1.3.0</version>
  <description>CRTK (Collaborative Robotics Toolkit) messages and services</description>
  <maintainer email="maintainers@users.noreply.github.com">flex_instrument_sim maintainers</maintainer>
  <license>MIT</license>
  <author email="anton.deguet@jhu.edu">Anton Deguet</author>
  <author email="alewi@uw.edu">Andy Lewis</author>
  <url type="website">https://crtk-robotics.readthedocs.io/en/latest/</url>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <build_depend>rosidl_cmake</build_depend>
  <build_depend>rosidl_generator_c</build_depend>
  <build_depend>rosidl_typesupport_c</build_depend>
  <build_depend>rosidl_typesupport_introspection_c</build_depend>
  <build_depend>rosidl_typesupport_fastrtps_c</build_depend>
  <build_depend>rosidl_generator_py</build_depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
