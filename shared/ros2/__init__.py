"""ROS 2 interop over rmw_zenoh without a ROS install: message types and CDR (rosbags), the
key expressions, attachments and liveliness tokens of rmw_zenoh's design document, and the
bridge between a ROS 2 graph and the slipguard bus (docs/ros2.md)."""
