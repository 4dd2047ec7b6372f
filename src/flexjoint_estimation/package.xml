<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexjoint_estimation</name>
  <version>0.1.0</version>
  <description>Load-side state estimators (KKF/DKF) and estimator node (seed ch. 3-5).</description>
  <!-- No project domain or list exists; an address at a domain we do not own would route reports
       to a stranger, so the RFC 2606 reserved .invalid stays until the project has one. -->
  <maintainer email="maintainers@flexjoint.invalid">flexjoint maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- launch/*.launch.py: `ros2 launch` (ros2launch) running launch_ros Node actions -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>flexjoint_sim</exec_depend>
  <!-- ROS package of the jazzy distribution (ros-jazzy-pinocchio): arm kinematics (arm/model.py) -->
  <exec_depend>pinocchio</exec_depend>
  <!-- pip key; brings the mcap reader (columnar.py) and its zstd/lz4 codecs -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- optional at run time: without it the fast offline replay declines with the reason -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- rosbag2 reader/writer without rosbag2 (bags are the learning medium) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
