"""The ROS-free core: scenarios (config), the plant without ROS, pacing, offline runs, process helpers."""
