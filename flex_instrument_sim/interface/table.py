"""The plant's interface in one table (INTERFACE.md): every topic it reads or writes, with its
type, QoS, direction, CSV columns and, for the fixed-shape messages, the CDR layout and the
numbers taken from a StepOutput.

The node, the recorder, re-simulation, the report, the benchmarks, the harness and the driver all
read this table. Adding an output is one `Port` row plus its `values` function (and, for a message
type not used yet, its layout in `cdr.py`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace
from typing import Callable, Optional

import numpy as np

from ..core.plant import CommandRefused
from ..physics import DriveMode, StepOutput
from . import cdr
from .qos import BEST_EFFORT, LATCHED, RELIABLE, SENSOR_DATA, Qos

NODE_NAME = "flex_instrument_plant"
#: frame_id of every stamped message: the tube frame (MODEL.md §1).
FRAME_ID = "tube"
#: The joints of joint_states, in order.
JOINT_NAMES = ("insertion",)


class Direction(enum.Enum):
    """What the plant does with a topic and when."""

    COMMAND = "command"        # read before each step: a drive command
    CLOCK_IN = "clock_in"      # read in external mode: the time to step to
    OUTPUT = "output"          # written at publish_rate
    MARKERS = "markers"        # written at marker_rate
    LATCHED = "latched"        # written once (transient local)
    STATUS = "status"          # written once a wall second (diagnostics)




@dataclass(frozen=True)
class Columns:
    """The CSV columns of a port's numbers: `names` once, or (per_node) node{i}_{name} for every
    node, proximal (0) to tip, the names varying fastest."""

    names: tuple[str, ...]
    per_node: bool = False

    def __call__(self, n_nodes: int) -> tuple[str, ...]:
        if not self.per_node:
            return self.names
        return tuple(f"node{i}_{name}" for i in range(n_nodes) for name in self.names)


def fixed(*names: str) -> Columns:
    """The same CSV columns whatever the node count."""
    return Columns(names)


def per_node(*names: str) -> Columns:
    """CSV columns node{i}_{name} for every node, proximal (0) to tip."""
    return Columns(names, per_node=True)


@dataclass(frozen=True)
class Port:
    """One topic of the plant.

    topic: relative (a namespace moves it) unless it starts with '/'. layout: the CDR layout for a
    plant of n nodes (None: a message the ROS layer builds, such as markers, or one of varying
    shape). values: an output's numbers from a StepOutput, in layout order. columns: the CSV
    columns of those numbers. command: an input's drive mode and value from its serialized bytes
    (raises CommandRefused saying why there is none). held: its velocity commands hold until the
    next command instead of expiring after command_timeout (a stream sent only on change).
    """

    name: str
    topic: str
    type_name: str
    direction: Direction
    qos: Qos
    layout: Optional[Callable[[int], cdr.Layout]] = None
    values: Optional[Callable[[StepOutput], np.ndarray]] = None
    columns: Optional[Columns] = None
    command: Optional[Callable[[bytes], tuple[DriveMode, float]]] = None
    held: bool = False

    def full_topic(self, namespace: str) -> str:
        """The absolute topic name in namespace ('' or '/left')."""
        return self.topic if self.topic.startswith("/") else f"{namespace.rstrip('/')}/{self.topic}"


# -- the numbers of each output, from a StepOutput ---------------------------------------------

def quaternion_z(angle_rad: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) of rotations by angle_rad about +Z."""
    half = 0.5 * np.asarray(angle_rad, dtype=float)
    quaternions = np.zeros(half.shape + (4,))
    quaternions[..., 2] = np.sin(half)
    quaternions[..., 3] = np.cos(half)
    return quaternions


def _tip_pose(out: StepOutput) -> np.ndarray:
    return np.concatenate([out.node_positions_m[-1], quaternion_z(out.node_angles_rad[-1])])


def _tip_twist(out: StepOutput) -> np.ndarray:
    return np.concatenate([out.node_velocities_m_s[-1], out.node_angular_velocities_rad_s[-1]])


def _tip_wrench(out: StepOutput) -> np.ndarray:
    return np.concatenate([out.tip_load_force_n, out.tip_load_moment_nm])


def _proximal_wrench(out: StepOutput) -> np.ndarray:
    return np.concatenate([out.drive_force_n, out.drive_moment_nm])


def _tube_wrench(out: StepOutput) -> np.ndarray:
    return np.concatenate([out.wall_force_n, out.wall_moment_nm])


def _contact_forces(out: StepOutput) -> np.ndarray:
    return np.column_stack([out.node_positions_m, out.contact_force_n, out.normal_force_n,
                            out.tangential_force_n]).ravel()


def _nodes(out: StepOutput) -> np.ndarray:
    return np.column_stack([out.node_positions_m, quaternion_z(out.node_angles_rad)]).ravel()


def _joint_states(out: StepOutput) -> np.ndarray:
    """position, velocity and effort of each joint (in that order, as the layout has them)."""
    return np.array([out.insertion_m, out.node_velocities_m_s[0, 0], out.drive_force_n[0]])


def _no_values(out: StepOutput) -> np.ndarray:
    return np.zeros(0)


# -- the command of each input, from its serialized bytes ----------------------------------------

_FLOAT64 = cdr.float64()


def _float64_command(mode: DriveMode) -> Callable[[bytes], tuple[DriveMode, float]]:
    def command(data: bytes) -> tuple[DriveMode, float]:
        try:
            return mode, _FLOAT64.values_of(data)[0]
        except cdr.LayoutMismatch as error:
            raise CommandRefused(f"not a std_msgs/Float64 the plant can read: {error}") from None
    return command


def joint_command(data: bytes) -> tuple[DriveMode, float]:
    """The insertion joint's command in a ros2_control-style JointState: its position if the
    position array is filled, else its velocity, else its effort (as topic_based_ros2_control
    sends the command interface it has)."""
    try:
        fields = cdr.read_joint_state(data)
    except cdr.LayoutMismatch as error:
        raise CommandRefused(str(error)) from None
    joint = JOINT_NAMES[0]
    if joint not in fields.names:
        raise CommandRefused(f"joint_commands names {list(fields.names)}, not the joint {joint!r}")
    index = fields.names.index(joint)
    for mode, values in ((DriveMode.POSITION, fields.position), (DriveMode.VELOCITY, fields.velocity),
                         (DriveMode.FORCE, fields.effort)):
        if len(values) > index:
            return mode, values[index]
    raise CommandRefused(f"joint_commands fills none of position, velocity, effort for {joint!r}")


#: Columns of contact/forces per node (INTERFACE.md: x, y, z, fx, fy, fz, fn, ft).
CONTACT_COLUMNS = ("x_m", "y_m", "z_m", "fx_n", "fy_n", "fz_n", "fn_n", "ft_n")
POSE_COLUMNS = ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
WRENCH_COLUMNS = ("fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm")
#: The label of contact/forces' second dimension.
CONTACT_LABEL = "x,y,z,fx,fy,fz,fn,ft"


def _contact_layout(n_nodes: int) -> cdr.Layout:
    width = len(CONTACT_COLUMNS)
    return cdr.float64_multi_array([("node", n_nodes, width * n_nodes), (CONTACT_LABEL, width, width)])


PORTS: tuple[Port, ...] = (
    Port("position_cmd", "insertion/position_cmd", "std_msgs/msg/Float64", Direction.COMMAND, BEST_EFFORT,
         lambda n: _FLOAT64, columns=fixed("position_m"), command=_float64_command(DriveMode.POSITION)),
    Port("velocity_cmd", "insertion/velocity_cmd", "std_msgs/msg/Float64", Direction.COMMAND, BEST_EFFORT,
         lambda n: _FLOAT64, columns=fixed("velocity_m_s"), command=_float64_command(DriveMode.VELOCITY)),
    Port("force_cmd", "insertion/force_cmd", "std_msgs/msg/Float64", Direction.COMMAND, BEST_EFFORT,
         lambda n: _FLOAT64, columns=fixed("force_n"), command=_float64_command(DriveMode.FORCE)),
    Port("joint_commands", "joint_commands", "sensor_msgs/msg/JointState", Direction.COMMAND, BEST_EFFORT,
         command=joint_command, held=True),
    Port("external_clock", "/clock", "rosgraph_msgs/msg/Clock", Direction.CLOCK_IN, RELIABLE,
         lambda n: cdr.clock(), columns=fixed()),
    Port("tip_pose", "tip/pose", "geometry_msgs/msg/PoseStamped", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.stamped_doubles(7, FRAME_ID), _tip_pose, fixed(*POSE_COLUMNS)),
    Port("tip_twist", "tip/twist", "geometry_msgs/msg/TwistStamped", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.stamped_doubles(6, FRAME_ID), _tip_twist,
         fixed("vx_m_s", "vy_m_s", "vz_m_s", "wx_rad_s", "wy_rad_s", "wz_rad_s")),
    Port("tip_wrench", "tip/wrench", "geometry_msgs/msg/WrenchStamped", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.stamped_doubles(6, FRAME_ID), _tip_wrench, fixed(*WRENCH_COLUMNS)),
    Port("proximal_wrench", "proximal/wrench", "geometry_msgs/msg/WrenchStamped", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.stamped_doubles(6, FRAME_ID), _proximal_wrench, fixed(*WRENCH_COLUMNS)),
    Port("tube_wrench", "tube/wrench", "geometry_msgs/msg/WrenchStamped", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.stamped_doubles(6, FRAME_ID), _tube_wrench, fixed(*WRENCH_COLUMNS)),
    Port("contact_forces", "contact/forces", "std_msgs/msg/Float64MultiArray", Direction.OUTPUT, RELIABLE,
         _contact_layout, _contact_forces, per_node(*CONTACT_COLUMNS)),
    Port("nodes", "instrument/nodes", "geometry_msgs/msg/PoseArray", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.pose_array(n, FRAME_ID), _nodes, per_node(*POSE_COLUMNS)),
    Port("joint_states", "joint_states", "sensor_msgs/msg/JointState", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.joint_state(JOINT_NAMES, FRAME_ID), _joint_states,
         fixed("position_m", "velocity_m_s", "effort_n")),
    Port("clock", "/clock", "rosgraph_msgs/msg/Clock", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.clock(), _no_values, fixed()),
    Port("contact_markers", "contact/markers", "visualization_msgs/msg/MarkerArray", Direction.MARKERS, RELIABLE),
    Port("tube_markers", "tube/markers", "visualization_msgs/msg/MarkerArray", Direction.LATCHED, LATCHED),
    Port("diagnostics", "diagnostics", "diagnostic_msgs/msg/DiagnosticArray", Direction.STATUS, RELIABLE),
)

_BY_NAME = {port.name: port for port in PORTS}


def port(name: str) -> Port:
    """The port called name (KeyError naming the known ones otherwise)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no port {name!r}; the plant has {', '.join(_BY_NAME)}") from None


def ports(*directions: Direction) -> tuple[Port, ...]:
    """The ports with one of these directions, in table order."""
    return tuple(p for p in PORTS if p.direction in directions)


def owns_clock(time_mode: str) -> bool:
    """Whether the plant publishes /clock in this time mode (else it follows another node's)."""
    return time_mode != "external"


def ports_for(time_mode: str, joint_states_sensor_data: bool = False) -> tuple[Port, ...]:
    """The ports a plant in this time mode has: the clock either out or in; joint_states with
    SENSOR_DATA QoS if asked."""
    excluded = "external_clock" if owns_clock(time_mode) else "clock"
    chosen = tuple(p for p in PORTS if p.name != excluded)
    if joint_states_sensor_data:
        chosen = tuple(replace(p, qos=SENSOR_DATA) if p.name == "joint_states" else p for p in chosen)
    return chosen


def relative_topic(recorded: str, port_: Port) -> Optional[str]:
    """The namespace under which `recorded` is port_'s topic ('' at the root), or None."""
    if port_.topic.startswith("/"):
        return "" if recorded == port_.topic else None
    suffix = "/" + port_.topic
    return recorded[: -len(suffix)] if recorded.endswith(suffix) else None


class OutputEncoder:
    """Serializes the fixed-shape outputs of a plant of n_nodes (each port's layout built once)."""

    def __init__(self, n_nodes: int):
        self._layouts = {p.name: p.layout(n_nodes) for p in PORTS if p.values is not None}

    def encode(self, port_: Port, out: StepOutput) -> bytes:
        """port_'s message for out, stamped with out.time_s."""
        return self._layouts[port_.name].encode(port_.values(out), out.time_s)
