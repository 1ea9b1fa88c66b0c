"""A recording as streams of numbers.

The plant's ports are found among the recorded topics under any namespace and decoded all at once
with their CDR layouts (the node count from the recorded scenario, else from the message length);
each is checked against the reference decoder, the recording's own schemas, on its first and last
message. Every other topic is deserialized with its stored schema and flattened to its numeric
fields (bools as 0/1; strings carry no numbers)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Optional

import numpy as np
import yaml

from ..bag.reader import Recording
from ..bag.stored_types import StoredTypes, Undecodable
from ..core.config import ConfigError, Scenario, scenario_from_dict
from ..interface.cdr import Decoded, LayoutMismatch
from ..interface.table import BEND_JOINT, BEND_PLANE_JOINT, PARAMETER_EVENTS, Direction, Port, every_port_version, relative_topic
from ..physics import Tube
from ..physics.segments import BendingSection

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
#: A generic topic with more numeric fields than this per message is not written as CSV.
MAX_COLUMNS = 10_000
#: Every port of any plant, the planar model's version first where another differs.
_CANDIDATES = every_port_version()


@dataclass(frozen=True)
class Stream:
    """One topic's numbers: log times (s) and values (samples, ...), whose rows read in C order
    are the columns."""

    topic: str
    type_name: str
    time_s: np.ndarray
    columns: tuple[str, ...]
    values: np.ndarray
    #: The messages' header stamps (s: the simulated time of the state they describe), if they have one.
    stamp_s: Optional[np.ndarray] = None

    def table(self) -> np.ndarray:
        """The values as (samples, columns)."""
        return self.values.reshape(len(self.time_s), len(self.columns))


@dataclass(frozen=True)
class PlantStreams:
    """The plant's outputs under one namespace (None: not in the recording), its tube (None
    without a readable recorded scenario; a bending section at its configured angle) and the tube's
    bending section (None without one). Columns as interface.table has them."""

    namespace: str = ""
    tube: Optional[Tube] = None
    bending: Optional[BendingSection] = None
    joint_states: Optional[Stream] = None      # position_m, velocity_m_s, effort_n (planar); spatial: both joints
    tip_pose: Optional[Stream] = None
    tip_twist: Optional[Stream] = None
    tip_wrench: Optional[Stream] = None
    proximal_wrench: Optional[Stream] = None
    tube_wrench: Optional[Stream] = None
    contact_forces: Optional[Stream] = None    # values (samples, nodes, 8): x, y, z, fx, fy, fz, fn, ft
    nodes: Optional[Stream] = None             # values (samples, nodes, 7): x, y, z, qx, qy, qz, qw
    #: The exact values beside the measured ones (ground_truth/..., recorded with sensors: or link:)
    #: by measured port name, or None.
    ground_truth: Optional[dict[str, Stream]] = None

    @property
    def spatial(self) -> bool:
        """Whether joint_states has the spatial model's rotation joint."""
        return self.joint_states is not None and "rotation_position_rad" in self.joint_states.columns

    def joint_column(self, joint: str, kind: str) -> int:
        """The index among joint_states' columns of a joint's position, velocity or effort (kind),
        whatever joints the plant has (the planar model's alone: position_m, velocity_m_s, effort_n)."""
        columns = self.joint_states.columns
        for i, name in enumerate(columns):
            if name.startswith(f"{joint}_{kind}_") or (len(columns) == 3 and name.startswith(f"{kind}_")):
                return i
        raise KeyError(f"joint_states has no {kind} of joint {joint!r}: its columns are {', '.join(columns)}")

    def bend_rad_at(self, times_s: np.ndarray) -> Optional[np.ndarray]:
        """The bending section's angle (rad) at each of times_s (s of simulated time), as joint
        `bend` recorded it (the exact values where the recording has them) at the state nearest to
        each; None where the recording has no bend joint."""
        return self._joint_at(BEND_COLUMN, times_s)

    def bend_plane_rad_at(self, times_s: np.ndarray) -> Optional[np.ndarray]:
        """The plane the bending section bent in (rad) at each of times_s (s), as joint
        `bend_plane` recorded it (the spatial model's), like bend_rad_at; None without it."""
        return self._joint_at(BEND_PLANE_COLUMN, times_s)

    def _joint_at(self, column: str, times_s: np.ndarray) -> Optional[np.ndarray]:
        joints = (self.ground_truth or {}).get("joint_states") or self.joint_states
        if joints is None or column not in joints.columns:
            return None
        times = joints.time_s if joints.stamp_s is None else joints.stamp_s
        return joints.table()[nearest(times, np.asarray(times_s, dtype=float)), joints.columns.index(column)]

    def tube_at(self, time_s: float) -> Optional[Tube]:
        """The tube as it was at time_s (s): its bending section at the angle (and plane) recorded
        then (bend_rad_at, bend_plane_rad_at); the recorded tube where there is no bend to take."""
        when = np.array([time_s])
        angle = None if self.tube is None or self.bending is None else self.bend_rad_at(when)
        if angle is None:
            return self.tube
        plane = self.bend_plane_rad_at(when)
        return self.tube.bent(self.bending, float(angle[0]), None if plane is None else float(plane[0]))


#: joint_states' columns of the bending section's angle and of its plane (the spatial model's).
BEND_COLUMN = f"{BEND_JOINT}_position_rad"
BEND_PLANE_COLUMN = f"{BEND_PLANE_JOINT}_position_rad"


def nearest(time_s: np.ndarray, wanted_s: np.ndarray) -> np.ndarray:
    """For each wanted time, the index of the nearest of the sorted times."""
    if len(time_s) == 1:
        return np.zeros(len(wanted_s), dtype=int)
    right = np.clip(np.searchsorted(time_s, wanted_s), 1, len(time_s) - 1)
    left = right - 1
    return np.where(np.abs(time_s[left] - wanted_s) <= np.abs(time_s[right] - wanted_s), left, right)


#: The port names that PlantStreams has a field for.
PLANT_OUTPUTS = tuple(f.name for f in dataclasses.fields(PlantStreams)
                      if f.name not in ("namespace", "tube", "ground_truth"))
_TRUTH = "ground_truth_"


@dataclass(frozen=True)
class Streams:
    """Everything numeric in a recording: the plant's outputs, every decoded topic (the plant's
    included, in the recording's order), the topics left out and why, and how some topics were
    decoded where that is worth saying."""

    plant: PlantStreams
    decoded: dict[str, Stream]
    skipped: dict[str, str]
    notes: dict[str, str]


def recorded_scenario(recording: Recording) -> Optional[Scenario]:
    """The scenario the plant recorded in its metadata, if there is one that validates."""
    try:
        data = recording.scenario_data()
        return None if data is None else scenario_from_dict(data, f"{recording.path} (recorded scenario)")
    except (ConfigError, yaml.YAMLError):
        return None


def load(recording: Recording) -> Streams:
    """Decode every topic of the recording (see the module doc)."""
    scenario = recorded_scenario(recording)
    n_nodes = scenario.instrument.n_nodes if scenario is not None else None
    types = StoredTypes(recording)
    decoded: dict[str, Stream] = {}
    skipped: dict[str, str] = {}
    notes: dict[str, str] = {}
    found: dict[str, dict[str, Stream]] = {}  # namespace -> port name -> stream
    for topic, type_name in recording.topics.items():
        try:
            stream, note, plant_port = _decode(recording, topic, type_name, types, n_nodes)
        except Undecodable as error:
            skipped[topic] = str(error)
            continue
        decoded[topic] = stream
        if note:
            notes[topic] = note
        if plant_port is not None:
            port, namespace = plant_port
            found.setdefault(namespace, {})[port.name] = stream
    return Streams(_plant_streams(found, scenario.tube if scenario is not None else None,
                                  scenario.bending if scenario is not None else None), decoded, skipped, notes)


def _decode(recording: Recording, topic: str, type_name: str, types: StoredTypes,
            n_nodes: Optional[int]) -> tuple[Stream, Optional[str], Optional[tuple[Port, str]]]:
    """(topic's stream, how it was decoded where worth saying, the plant port and namespace it
    was decoded as); Undecodable saying why it cannot be."""
    if not recording.counts.get(topic):
        raise Undecodable("0 messages")
    if topic == PARAMETER_EVENTS.topic and type_name == PARAMETER_EVENTS.type_name:
        # field by field, the parameters' names (strings) would be lost and their values mixed up
        raise Undecodable("parameter changes, listed by name in summary.json (parameter_changes), not a CSV")
    if type_name == MARKER_ARRAY:
        # thousands of columns of colours and points, a third of a long report's time
        raise Undecodable("markers: drawings of contact/forces and of the recorded tube, not a CSV")
    deserialize = types.deserializer(topic)
    times, payloads = recording.payloads(topic)
    notes = []
    for plant_port in _plant_ports(topic, type_name):
        try:
            return _port_stream(plant_port[0], topic, type_name, times, payloads, n_nodes, deserialize), None, plant_port
        except LayoutMismatch as error:
            notes.append(f"not the plant's {plant_port[0].name} layout ({error})")
    if notes:
        notes = [" nor ".join(notes) + ", decoded field by field"]
    stream, left_out = _generic_stream(topic, type_name, times, payloads, deserialize)
    if left_out:
        notes.append(f"left out {left_out} of {len(payloads)} messages whose fields differ from the first's")
    return stream, "; ".join(notes) or None, None


def _plant_ports(topic: str, type_name: str) -> list[tuple[Port, str]]:
    """(each version of the fixed-shape port that topic is, its namespace): none, one, or the
    planar and spatial model's. The clock the plant follows is another node's: only the one it
    publishes counts."""
    found = []
    for port in _CANDIDATES:
        if port.layout is None or port.columns is None or port.direction is Direction.CLOCK_IN:
            continue
        namespace = relative_topic(topic, port)
        if namespace is not None and type_name == port.type_name:
            found.append((port, namespace))
    return found


def _node_count(port: Port, length: int) -> int:
    """The node count whose layout of port has messages of `length` bytes (a layout's length
    grows linearly with the node count)."""
    one, two = (len(port.layout(n).template) for n in (1, 2))
    if one == two:
        return 1
    count, rest = divmod(length - one, two - one)
    if rest or count < 0:
        raise LayoutMismatch(f"{length}-byte messages fit no node count")
    return count + 1


def _port_stream(port: Port, topic: str, type_name: str, times: np.ndarray, payloads: list[bytes],
                 n_nodes: Optional[int], deserialize: Callable[[bytes], object]) -> Stream:
    """The port's numbers decoded with its layout; LayoutMismatch if the messages do not have it
    or the reference decoder reads the first or last message otherwise."""
    n_nodes = n_nodes or _node_count(port, len(payloads[0]))
    decoded = port.layout(n_nodes).decode(payloads)
    for index in (0, len(payloads) - 1):
        if not _agrees(decoded, index, [value for _, value in numeric_fields(deserialize(payloads[index]))]):
            raise LayoutMismatch(f"message {index} reads otherwise with the stored schema")
    columns, values = port.columns(n_nodes), decoded.values
    if not columns:  # a message that is its stamp alone (the clock): the stamp is its number
        columns, values = ("stamp_s",), decoded.stamp_s[:, None]
    if port.columns.per_node:
        values = values.reshape(len(payloads), n_nodes, len(port.columns.names))
    return Stream(topic, type_name, times, columns, values, decoded.stamp_s)


def _agrees(decoded: Decoded, index: int, reference: list[float]) -> bool:
    """Whether message index's numbers by the reference decoder agree with the layout's. Every
    plant layout has its stamp (sec, nanosec) as the message's first numbers and its float64
    slots as the last."""
    values = decoded.values[index]
    stamp = 0 if decoded.stamp_s is None else 2
    if len(reference) < stamp + len(values):
        return False
    if stamp and reference[0] + reference[1] * 1e-9 != decoded.stamp_s[index]:
        return False
    return np.array_equal(reference[len(reference) - len(values):], values, equal_nan=True)


def _generic_stream(topic: str, type_name: str, times: np.ndarray, payloads: list[bytes],
                    deserialize: Callable[[bytes], object]) -> tuple[Stream, int]:
    """(the topic's numeric fields as columns, the messages left out): the first message fixes
    the columns, and messages with other fields (other sequence lengths) are left out."""
    columns = tuple(name for name, _ in numeric_fields(deserialize(payloads[0])))
    if not columns:
        raise Undecodable("no numeric fields")
    if len(columns) > MAX_COLUMNS:
        raise Undecodable(f"{len(columns)} numeric fields per message, more than the {MAX_COLUMNS} CSV columns allowed")
    rows, kept = [], []
    for index, data in enumerate(payloads):
        fields = numeric_fields(deserialize(data))
        if tuple(name for name, _ in fields) == columns:
            rows.append([value for _, value in fields])
            kept.append(index)
    values = np.asarray(rows, dtype=float).reshape(len(rows), len(columns))
    return Stream(topic, type_name, times[kept], columns, values), len(payloads) - len(kept)


def numeric_fields(message: object) -> list[tuple[str, float]]:
    """(column, value) of every number in a rosbags message, depth first: nested fields as a.b,
    sequence elements as a[0]; bools as 0/1; strings skipped."""
    found: list[tuple[str, float]] = []
    _flatten(message, "", found)
    return found


def _flatten(value: object, name: str, found: list[tuple[str, float]]) -> None:
    if isinstance(value, (bool, int, float)):
        found.append((name, float(value)))
    elif isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf":
            found.extend((f"{name}[{i}]", float(v)) for i, v in enumerate(value.tolist()))
    elif isinstance(value, (list, tuple)):
        for i, element in enumerate(value):
            _flatten(element, f"{name}[{i}]", found)
    elif dataclasses.is_dataclass(value):
        for field in _field_names(type(value)):
            _flatten(getattr(value, field), f"{name}.{field}" if name else field, found)


@lru_cache(maxsize=None)
def _field_names(message_class: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(message_class) if f.name != "__msgtype__")


def _plant_streams(found: dict[str, dict[str, Stream]], tube: Optional[Tube],
                   bending: Optional[BendingSection]) -> PlantStreams:
    """The outputs under the namespace that has the most of them (the first such, sorted)."""
    if not found:
        return PlantStreams(tube=tube, bending=bending)
    namespace = max(sorted(found), key=lambda ns: sum(name in PLANT_OUTPUTS for name in found[ns]))
    outputs = {name: stream for name, stream in found[namespace].items() if name in PLANT_OUTPUTS}
    truth = {name.removeprefix(_TRUTH): stream for name, stream in found[namespace].items() if name.startswith(_TRUTH)}
    return PlantStreams(namespace, tube, bending, **outputs, ground_truth=truth or None)
