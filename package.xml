<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>damper_ros</name>
  <version>0.1.0</version>
  <description>
    A live force source for the passive sub-piston oil damper of Watanabe and Yoshikawa (2024):
    a ROS-free numerical core (the structure-preserving midpoint scheme with its energy ledger),
    an offline simulator, and an rclpy node that streams the damper force and the sub-piston
    energies from a displacement topic.
  </description>
  <maintainer email="damper-ros@example.com">damper_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the optional C kernel (damper_ros/core/_kernel.c); without it the Python loops run -->
  <build_depend>python3-dev</build_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the rig engineer's tools: damper_dyno, damper_fit, damper_sweep, bag replay -->
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <!-- no rosdep key: rosbags (the pure Python bag reader and writer) and pyarrow (Parquet
       tables of damper_sweep, optional): pip install rosbags pyarrow -->

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
