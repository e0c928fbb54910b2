<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- tf2_msgs' TFMessage, built from its interface definition for environments without a ROS 2
     install (PyPI ships no tf2_msgs wheel). scripts/build_interfaces.sh builds it into .venv;
     on a real ROS 2 Jazzy install the system tf2_msgs is used instead and this is never built. -->
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>tf2_msgs/TFMessage (the /tf and /tf_static message), same definition as ROS 2 Jazzy's.</description>
  <maintainer email="sesc-ros@example.com">sesc_ros developers</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
