"""The plant's runtime parameter changes as rcl_interfaces/ParameterEvent messages on
/parameter_events (where rclpy publishes every node's), serialized and read with rosbags' Jazzy
typestore. Every runtime parameter of the plant is a double.

Serialized here rather than by rclpy: rclpy's bytes for a ParameterEvent end in 8 bytes more than
the message (its size estimate), which rosbags, and so Foxglove-side readers built on it, refuse."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..interface.cdr import nanoseconds, stamp_parts
from ..interface.table import PARAMETER_EVENTS
from .reader import Recording, RecordingError
from .schema import jazzy_typestore
from .stored_types import StoredTypes, Undecodable

TYPE_NAME = PARAMETER_EVENTS.type_name
#: rcl_interfaces/msg/ParameterType: a double parameter.
PARAMETER_DOUBLE = 3


def _double_value(value: float):
    return jazzy_typestore().types["rcl_interfaces/msg/ParameterValue"](
        type=PARAMETER_DOUBLE, bool_value=False, integer_value=0, double_value=float(value), string_value="",
        byte_array_value=np.zeros(0, np.uint8), bool_array_value=np.zeros(0, bool),
        integer_array_value=np.zeros(0, np.int64), double_array_value=np.zeros(0, np.float64), string_array_value=[])


def serialize_parameter_event(node_name: str, time_s: float, changed: Sequence[tuple[str, float]]) -> bytes:
    """The ParameterEvent of node_name (fully qualified) changing these double parameters
    (name, value) at time_s (plant time, s), as CDR bytes."""
    store = jazzy_typestore()
    types = store.types
    sec, nanosec = stamp_parts(time_s)
    event = types[TYPE_NAME](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), node=node_name, new_parameters=[],
        changed_parameters=[types["rcl_interfaces/msg/Parameter"](name=name, value=_double_value(value))
                            for name, value in changed],
        deleted_parameters=[])
    return bytes(store.serialize_cdr(event, TYPE_NAME))


def recorded_parameter_changes(source: Recording) -> list[tuple[int, bytes, list[tuple[str, float]]]]:
    """(log time ns, serialized ParameterEvent, its changed double parameters as (name, value)) of
    every event on /parameter_events in source, in time order as `payloads` gives them (none in a
    recording from before the plant recorded them)."""
    topic = PARAMETER_EVENTS.topic
    if topic not in source.topics:
        return []
    try:
        deserialize = StoredTypes(source).deserializer(topic)
        times, payloads = source.payloads(topic)
        events = [(nanoseconds(t), data, deserialize(data)) for t, data in zip(times, payloads)]
    except Undecodable as problem:
        raise RecordingError(f"{source.path}: {topic}: {problem}") from None
    return [(time_ns, data, [(p.name, float(p.value.double_value)) for p in event.changed_parameters
                             if p.value.type == PARAMETER_DOUBLE]) for time_ns, data, event in events]
