"""ROS 2 glue on top of the plant: the plant node, the scenario driver and message conversion."""
