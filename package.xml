<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ff_snap_ros</name>
  <version>0.1.0</version>
  <description>
    Sampled-data acceleration and snap feedforward for ROS 2 Jazzy: basis
    functions from the multirate zero-order-hold differentiator (Mae et al.,
    IFAC 2022), a snap-limited trajectory planner, an exact sampled-data
    simulator of a multi-modal motion stage, feedback, logging and
    norm-optimal ILC tuning of the physical parameters.
  </description>
  <maintainer email="maintainers@ff-snap-ros.dev">ff_snap_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>unique_identifier_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- PNG plots (Bode, error plots, ILC convergence). -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Run recorder (rosbag2 MCAP bags): the rosdep key (pip) that installs
       mcap-ros2-support and with it mcap, lz4 and zstandard. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- The recorder reads the bag metadata (YAML) and the message layouts
       (rosidl_parser) to store exact CDR. -->
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
