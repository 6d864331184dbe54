<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rfsea_ros</name>
  <version>0.1.0</version>
  <description>
    External force estimation for a 2-DOF XY stage driven by reaction-force-sensing series
    elastic actuators (RFSEA): model, load force observer, Kalman observers and smoother,
    plant simulator, and ROS 2 nodes publishing the estimate as geometry_msgs/WrenchStamped.
  </description>
  <maintainer email="maintainers@rfsea-ros.org">rfsea_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- backend:=canopen only (pip: canopen, python-can, msgpack) -->
  <exec_depend version_gte="2.4" version_lt="3">python3-canopen</exec_depend>
  <exec_depend version_gte="4.4" version_lt="5">python3-can</exec_depend>
  <exec_depend version_gte="1.0" version_lt="2">python3-msgpack</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
