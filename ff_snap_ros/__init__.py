"""ff_snap_ros: sampled-data acceleration and snap feedforward for ROS 2."""
