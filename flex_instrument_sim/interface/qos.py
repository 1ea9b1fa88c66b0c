"""The QoS of the plant's topics as rosbag2 records them (no other imports: the recording's
writer process reads it without the physics)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Qos:
    """The part of a QoS profile that the plant sets and rosbag2 records (v9 metadata names)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 10

    def as_dict(self) -> dict:
        """rosbag2's offered_qos_profiles entry."""
        unset = {"sec": 0, "nsec": 0}
        return {
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability, "deadline": unset, "lifespan": unset, "liveliness": "automatic",
            "liveliness_lease_duration": unset, "avoid_ros_namespace_conventions": False,
        }


RELIABLE = Qos()
BEST_EFFORT = Qos(reliability="best_effort")
LATCHED = Qos(durability="transient_local", depth=1)
#: rclpy's qos_profile_sensor_data, for joint_states when a controller subscribes that way.
SENSOR_DATA = Qos(reliability="best_effort", depth=5)
