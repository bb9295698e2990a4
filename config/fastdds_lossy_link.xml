<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS 2.14 (rmw_fastrtps_cpp, Jazzy) profile for a lossy link between
  hosts: FASTRTPS_DEFAULT_PROFILES_FILE=<this file>.

  A reliable writer learns that a reader lost a sample from the reader's
  ACKNACK, and a reader sends one only in answer to a HEARTBEAT.  In
  lockstep nothing else is sent until the lost sample arrives, so with
  Fast DDS's default heartbeat period (3 s) every lost packet stalls the
  loop for up to 3 s (186 samples at 5 % loss: 69 s instead of 0.6 s).
  Heartbeats every 10 ms (sent only while a sample is unacknowledged) and
  no response delays repair a loss within about a period.  Only timing
  changes: the ROS QoS of every endpoint (reliability, durability, depth)
  still comes from the node.  docs/interfaces.md, "Two hosts on one
  machine"; measured in docs/benchmarks.md.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="ff_snap_ros_lossy_link_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </heartbeatPeriod>
      <nackResponseDelay>
        <sec>0</sec>
        <nanosec>0</nanosec>
      </nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="ff_snap_ros_lossy_link_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay>
        <sec>0</sec>
        <nanosec>0</nanosec>
      </heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
