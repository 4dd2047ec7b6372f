<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexjoint_control</name>
  <version>0.1.0</version>
  <description>Real-time controllers (feedforward + PID, friction compensation, DOB, ARC) and controller node (seed ch. 6-7).</description>
  <!-- No project domain or list exists; an address at a domain we do not own would route reports
       to a stranger, so the RFC 2606 reserved .invalid stays until the project has one. -->
  <maintainer email="maintainers@flexjoint.invalid">flexjoint maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>flexjoint_sim</exec_depend>
  <exec_depend>flexjoint_estimation</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- python-control: rosdistro has no python3-control key (and Ubuntu/Debian no apt package);
       its key is the pip one, python-control-pip (pip package `control`) -->
  <exec_depend>python-control-pip</exec_depend>
  <!-- ROS package of the jazzy distribution (ros-jazzy-pinocchio): IMU kinematics of the ch. 4 study (repro_ch4.py) -->
  <exec_depend>pinocchio</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
