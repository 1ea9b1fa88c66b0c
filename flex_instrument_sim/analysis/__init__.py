"""Turning time series into numbers and figures (no ROS)."""
