"""Recording runs to rosbag2-compatible MCAP, reading them back, replay and re-simulation."""
