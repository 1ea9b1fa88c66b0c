"""Recordings without ROS: rosbag2-compatible MCAP written and read, message schemas, the plant's
recorder, doctor and re-simulation."""
