"""The plant's interface in one table (INTERFACE.md): every topic it reads or writes, with its
type, QoS, direction, CSV columns and, for the fixed-shape messages, the CDR layout and the
numbers taken from a StepOutput.

The node, the recorder, re-simulation, the report, the benchmarks, the harness and the driver all
read this table. Adding an output is one `Port` row plus its `values` function (and, for a message
type not used yet, its layout in `cdr.py`).

Beside the plant's own ports, the CRTK ones (`Port.crtk`, `CRTK_PORTS`: the names and payloads
of the Collaborative Robotics Toolkit that dVRK-style teleoperation code uses; node parameter
crtk_interface) read and write the same things under CRTK's names.

The spatial model (`instrument.model: spatial`) has the same ports plus the rotation commands
(`ROTATION_PORTS`), and its joint_states and joint_commands carry a second joint, `rotation`
(`model_ports(True)`, `ports_for(..., spatial=True)`); the planar model's ports are `PORTS`,
unchanged. A tube with a steerable bending section adds its joints after those (`bend`, and
`bend_plane` where the model turns the section's plane: core.plant.bend_joints) and their commands
(`BEND_PORTS`): `model_ports(spatial, bend)`, `ports_for(..., bend=...)`. Poses carry the node
frames' orientations: about Z from the heading in the planar model, the full 3-D one in the
spatial model.

With `sensors:` or `link:` (interface/impairments.py) the periodic outputs are measured, delayed
and lost; the GROUND_TRUTH rows (`ground_truth/...`, copies of the measured outputs' rows) carry
their exact values beside them.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass, replace
from typing import Callable, Optional

import numpy as np

from ..core.plant import BEND_JOINT, BEND_PLANE_JOINT, BendMode, CommandRefused, Disabled, Plant
from ..physics import DriveMode, RotationMode, StepOutput
from ..physics.spatial.model import SpatialStepOutput
from ..physics.spatial.rotation import Quaternion
from . import cdr
from .qos import BEST_EFFORT, LATCHED, RELIABLE, SENSOR_DATA, Qos

NODE_NAME = "flex_instrument_plant"
#: frame_id of every stamped message: the tube frame (MODEL.md §1).
FRAME_ID = "tube"
#: The joints of joint_states, in order: the planar model's, the spatial model's.
JOINT_NAMES = ("insertion",)
SPATIAL_JOINT_NAMES = ("insertion", "rotation")
#: The bending section's joints, as many as a plant steers (core.plant.bend_joints), after the drive's.
BEND_JOINT_NAMES = (BEND_JOINT, BEND_PLANE_JOINT)
#: A command: an insertion mode (m, m/s, N), a rotation mode (rad, rad/s, N m) or a bending
#: section's (rad, rad/s), and its value.
AxisCommand = tuple[DriveMode | RotationMode | BendMode, float]


class Direction(enum.Enum):
    """What the plant does with a topic and when."""

    COMMAND = "command"        # read before each step: a drive command
    CLOCK_IN = "clock_in"      # read in external mode: the time to step to
    OUTPUT = "output"          # written at publish_rate
    GROUND_TRUTH = "ground_truth"  # an output's exact values at publish_rate, beside the measured ones (sensors:)
    MARKERS = "markers"        # written at marker_rate
    LATCHED = "latched"        # written once (transient local)
    STATUS = "status"          # written once a wall second (diagnostics)
    PARAMETERS = "parameters"  # rclpy's /parameter_events: recorded when a runtime parameter changes
    STATE = "state"            # written on every change of the operating state and once a wall second
    STATE_COMMAND = "state_command"  # read before each step: a change of the operating state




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
    columns of those numbers. command: an input's commands (one per joint it sets, each a mode and a
    value) from its serialized bytes (raises CommandRefused saying why there is none). held: its
    velocity commands hold until the next command instead of expiring after command_timeout (a
    stream sent only on change). move: its positions are goals, each reached as one move (CRTK's
    move_jp). crtk: part of the CRTK interface (left out with crtk_interface false). values_of: the
    plant's own output whose values this one carries (CRTK's measured_*: one measurement for both).
    """

    name: str
    topic: str
    type_name: str
    direction: Direction
    qos: Qos
    layout: Optional[Callable[[int], cdr.Layout]] = None
    values: Optional[Callable[[StepOutput], np.ndarray]] = None
    columns: Optional[Columns] = None
    command: Optional[Callable[[bytes], tuple[AxisCommand, ...]]] = None
    held: bool = False
    move: bool = False
    crtk: bool = False
    values_of: Optional[str] = None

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


#: (x, y, z, w) of the model's (w, x, y, z) quaternions.
_XYZW = [Quaternion.X, Quaternion.Y, Quaternion.Z, Quaternion.W]


def orientations_xyzw(out: StepOutput) -> np.ndarray:
    """(n, 4) node orientations (x, y, z, w; node frame in the tube frame: e_x along the wire):
    the spatial model's own, the planar model's about Z by the heading."""
    if isinstance(out, SpatialStepOutput):
        return out.node_orientations[:, _XYZW]
    return quaternion_z(out.node_angles_rad)


def _tip_pose(out: StepOutput) -> np.ndarray:
    return np.concatenate([out.node_positions_m[-1], orientations_xyzw(out)[-1]])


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
    return np.column_stack([out.node_positions_m, orientations_xyzw(out)]).ravel()


def _joint_states(out: StepOutput) -> np.ndarray:
    """position, velocity and effort of each joint (in that order, as the layout has them)."""
    return np.array([out.insertion_m, out.node_velocities_m_s[0, 0], out.drive_force_n[0]])


def _spatial_joint_states(out: SpatialStepOutput) -> np.ndarray:
    """Insertion and rotation: positions (m, rad), velocities (m/s, rad/s: the proximal node's
    about X), efforts (N, N m about X)."""
    return np.array([out.insertion_m, out.drive_rotation_rad, out.node_velocities_m_s[0, 0],
                     out.node_angular_velocities_rad_s[0, 0], out.drive_force_n[0], out.drive_torque_nm])


def _setpoint_js(out: StepOutput) -> np.ndarray:
    """The drive's setpoint of each joint: positions, then velocities, then efforts (layout order)."""
    return out.drive_setpoint.T.ravel()


def _bent_setpoint_js(out: StepOutput) -> np.ndarray:
    """_setpoint_js with the bending section's joints after the drive's (their setpoint is where
    the plant sets the section: bend_state)."""
    return np.concatenate([out.drive_setpoint, out.bend_state]).T.ravel()


def _with_bend(drive_values: Callable[[StepOutput], np.ndarray], drive_joints: int) -> Callable[[StepOutput], np.ndarray]:
    """joint_states' values of the drive's joints followed, in each of position, velocity and
    effort, by the bending section's (out.bend_state: rad, rad/s, N m)."""
    def values(out: StepOutput) -> np.ndarray:
        return np.concatenate([drive_values(out).reshape(3, drive_joints), out.bend_state.T], axis=1).ravel()
    return values


def _no_values(out: StepOutput) -> np.ndarray:
    return np.zeros(0)


# -- the command of each input, from its serialized bytes ----------------------------------------

_FLOAT64 = cdr.float64()


def _float64_command(mode: DriveMode | RotationMode | BendMode) -> Callable[[bytes], tuple[AxisCommand, ...]]:
    def command(data: bytes) -> tuple[AxisCommand, ...]:
        try:
            return ((mode, _FLOAT64.values_of(data)[0]),)
        except cdr.LayoutMismatch as error:
            raise CommandRefused(f"not a std_msgs/Float64 the plant can read: {error}") from None
    return command


#: Each joint's modes for JointState's position, velocity and effort arrays (the plant refuses a
#: bending section's effort: it is steered by angle or rate).
_JOINT_MODES = {"insertion": (DriveMode.POSITION, DriveMode.VELOCITY, DriveMode.FORCE),
                "rotation": (RotationMode.POSITION, RotationMode.VELOCITY, RotationMode.TORQUE),
                BEND_JOINT: (BendMode.POSITION, BendMode.VELOCITY, BendMode.EFFORT),
                BEND_PLANE_JOINT: (BendMode.PLANE_POSITION, BendMode.PLANE_VELOCITY, BendMode.PLANE_EFFORT)}
#: Each joint's units in joint_states' columns: position, velocity, effort.
_JOINT_UNITS = {"insertion": ("m", "m_s", "n"), "rotation": ("rad", "rad_s", "nm"), BEND_JOINT: ("rad", "rad_s", "nm"),
                BEND_PLANE_JOINT: ("rad", "rad_s", "nm")}


def joint_columns(joints: tuple[str, ...]) -> Columns:
    """joint_states' CSV columns for these joints: the planar model's position_m, velocity_m_s,
    effort_n; with more joints {joint}_{position|velocity|effort}_{unit}, positions first."""
    if joints == JOINT_NAMES:
        return fixed("position_m", "velocity_m_s", "effort_n")
    return fixed(*(f"{joint}_{kind}_{_JOINT_UNITS[joint][k]}" for k, kind in enumerate(("position", "velocity", "effort"))
                   for joint in joints))


def joint_command(data: bytes, joints: tuple[str, ...] = JOINT_NAMES) -> tuple[AxisCommand, ...]:
    """The commands in a ros2_control-style JointState for those of `joints` it names (the
    planar model's: insertion, which it must name; the spatial model's: insertion and rotation,
    one of them at least), in the message's order: each joint's position if the position array
    is filled for it, else its velocity, else its effort (as topic_based_ros2_control sends the
    command interface it has)."""
    try:
        fields = cdr.read_joint_state(data)
    except cdr.LayoutMismatch as error:
        raise CommandRefused(str(error)) from None
    named = [joint for joint in fields.names if joint in joints]
    if not named:
        wanted = f"the joint {joints[0]!r}" if len(joints) == 1 else f"any of the joints {', '.join(map(repr, joints))}"
        raise CommandRefused(f"joint_commands names {list(fields.names)}, not {wanted}")
    commands = []
    for joint in named:
        index = fields.names.index(joint)
        filled = [(mode, values[index]) for mode, values in zip(
            _JOINT_MODES[joint], (fields.position, fields.velocity, fields.effort)) if len(values) > index]
        if not filled:
            raise CommandRefused(f"joint_commands fills none of position, velocity, effort for {joint!r}")
        commands.append(filled[0])
    return tuple(commands)


#: The field of a CRTK joint command, by its index in _JOINT_MODES' tuples.
_CRTK_FIELDS = ("position", "velocity", "effort")


def crtk_command(data: bytes, field: int, topic: str, joints: tuple[str, ...] = JOINT_NAMES) -> tuple[AxisCommand, ...]:
    """A CRTK joint command (servo_jp, move_jp: field 0, positions; servo_jv: 1, velocities;
    servo_jf: 2, efforts) from a sensor_msgs/JointState: its values for `joints` in that order
    (measured_js') when it names no joint, as crtk_python_client sends them, else for the joints
    it names (each one of `joints`); as many values as joints either way."""
    try:
        fields = cdr.read_joint_state(data)
    except cdr.LayoutMismatch as error:
        raise CommandRefused(str(error)) from None
    values = (fields.position, fields.velocity, fields.effort)[field]
    names = fields.names or joints
    unknown = [name for name in names if name not in joints]
    if unknown:
        raise CommandRefused(f"{topic} names {unknown}; the joints are {', '.join(joints)}")
    if len(values) != len(names):
        which = f"the {len(names)} joints it names" if fields.names else \
            f"the {len(joints)} of measured_js ({', '.join(joints)})"
        raise CommandRefused(f"{topic} has {len(values)} {_CRTK_FIELDS[field]} values for {which}")
    return tuple((_JOINT_MODES[name][field], value) for name, value in zip(names, values))


#: What CRTK's state_command asks: enable, disable (hold and refuse motion), pause and resume (the
#: plant's pause), home (answered: the plant is always homed), reset (the plant's reset: clears a fault).
STATE_COMMANDS = ("enable", "disable", "pause", "resume", "home", "reset")


def state_command(data: bytes) -> str:
    """The word of a serialized crtk_msgs/StringStamped state_command (CommandRefused if it is not one of STATE_COMMANDS)."""
    try:
        word = cdr.read_string_stamped(data)
    except cdr.LayoutMismatch as error:
        raise CommandRefused(str(error)) from None
    if word not in STATE_COMMANDS:
        raise CommandRefused(f"state_command {word!r} is not one of {', '.join(STATE_COMMANDS)}")
    return word


def apply_state_command(plant: Plant, word: str) -> None:
    """What a state_command does to the plant itself (pause, resume and home change nothing here)."""
    if word == "enable":
        plant.enable()
    elif word == "disable":
        plant.disable()
    elif word == "reset":
        plant.reset()


def operating_state(plant: Plant, paused: bool) -> str:
    """CRTK's operating state of the plant: FAULT, DISABLED, PAUSED or ENABLED (in that precedence)."""
    if plant.fault is not None:
        return "FAULT"
    if not plant.enabled:
        return "DISABLED"
    return "PAUSED" if paused else "ENABLED"


def apply_command(plant: Plant, port_: Port, data: bytes) -> int:
    """Apply an input's serialized command(s) to the plant; returns how many it applied. Each
    joint's command is applied or refused on its own: CommandRefused (after the others were
    applied) names the refused ones; Disabled, for all of them, while the drive is disabled."""
    if not plant.enabled:
        raise Disabled(f"the drive is disabled: {port_.topic} refused (state_command enable enables it)")
    refused, applied = [], 0
    for mode, value in port_.command(data):
        try:
            plant.command(mode, value, expires=not port_.held, move=port_.move)
            applied += 1
        except CommandRefused as refusal:
            refused.append(str(refusal))
    if refused:
        raise CommandRefused("; ".join(refused))
    return applied


#: Columns of contact/forces per node (INTERFACE.md: x, y, z, fx, fy, fz, fn, ft).
CONTACT_COLUMNS = ("x_m", "y_m", "z_m", "fx_n", "fy_n", "fz_n", "fn_n", "ft_n")
POSE_COLUMNS = ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
WRENCH_COLUMNS = ("fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm")
#: The label of contact/forces' second dimension.
CONTACT_LABEL = "x,y,z,fx,fy,fz,fn,ft"


def _float64_port(name: str, topic: str, column: str, mode: DriveMode | RotationMode | BendMode) -> Port:
    """A best-effort std_msgs/Float64 command of one axis' mode."""
    return Port(name, topic, "std_msgs/msg/Float64", Direction.COMMAND, BEST_EFFORT, lambda n: _FLOAT64,
                columns=fixed(column), command=_float64_command(mode))


def _contact_layout(n_nodes: int) -> cdr.Layout:
    width = len(CONTACT_COLUMNS)
    return cdr.float64_multi_array([("node", n_nodes, width * n_nodes), (CONTACT_LABEL, width, width)])


#: The topics under which the plant publishes the exact values of the measured outputs.
GROUND_TRUTH_NAMESPACE = "ground_truth"


def ground_truth(outputs) -> tuple[Port, ...]:
    """The ground-truth copies of outputs: ground_truth_{name} on ground_truth/{topic}."""
    return tuple(replace(p, name=f"ground_truth_{p.name}", topic=f"{GROUND_TRUTH_NAMESPACE}/{p.topic}",
                         direction=Direction.GROUND_TRUTH) for p in outputs)


_INPUTS_AND_OUTPUTS: tuple[Port, ...] = (
    _float64_port("position_cmd", "insertion/position_cmd", "position_m", DriveMode.POSITION),
    _float64_port("velocity_cmd", "insertion/velocity_cmd", "velocity_m_s", DriveMode.VELOCITY),
    _float64_port("force_cmd", "insertion/force_cmd", "force_n", DriveMode.FORCE),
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
         lambda n: cdr.joint_state(JOINT_NAMES, FRAME_ID), _joint_states, joint_columns(JOINT_NAMES)),
)
#: The outputs whose exact values are published beside the measured ones (publish_ground_truth).
GROUND_TRUTH_OF = ("joint_states", "tip_pose", "proximal_wrench", "tip_wrench")
PORTS: tuple[Port, ...] = _INPUTS_AND_OUTPUTS + ground_truth(p for p in _INPUTS_AND_OUTPUTS if p.name in GROUND_TRUTH_OF) + (
    Port("clock", "/clock", "rosgraph_msgs/msg/Clock", Direction.OUTPUT, RELIABLE,
         lambda n: cdr.clock(), _no_values, fixed()),
    Port("contact_markers", "contact/markers", "visualization_msgs/msg/MarkerArray", Direction.MARKERS, RELIABLE),
    Port("tube_markers", "tube/markers", "visualization_msgs/msg/MarkerArray", Direction.LATCHED, LATCHED),
    Port("diagnostics", "diagnostics", "diagnostic_msgs/msg/DiagnosticArray", Direction.STATUS, RELIABLE),
)


def _crtk_ports(joints: tuple[str, ...], own: dict[str, Port]) -> tuple[Port, ...]:
    """The CRTK ports of a plant with these joints, given its own ports by name (measured_* carry
    the values of joint_states and tip/*, from the same rows)."""
    def joint_command(name: str, field: int, held: bool, move: bool = False) -> Port:
        return Port(name, name, "sensor_msgs/msg/JointState", Direction.COMMAND, BEST_EFFORT,
                    command=lambda data: crtk_command(data, field, name, joints), held=held, move=move, crtk=True)

    def renamed(name: str, of: str) -> Port:
        return replace(own[of], name=name, topic=name, crtk=True, values_of=of)

    return (
        Port("state_command", "state_command", "crtk_msgs/msg/StringStamped", Direction.STATE_COMMAND,
             Qos(durability="transient_local", depth=10), crtk=True),
        joint_command("servo_jp", 0, held=True),
        joint_command("servo_jv", 1, held=False),  # expires after command_timeout: a dead client stops the drive
        joint_command("servo_jf", 2, held=True),
        joint_command("move_jp", 0, held=True, move=True),
        renamed("measured_js", "joint_states"),
        Port("setpoint_js", "setpoint_js", "sensor_msgs/msg/JointState", Direction.OUTPUT, RELIABLE,
             lambda n: cdr.joint_state(joints, FRAME_ID), _setpoint_js, own["joint_states"].columns, crtk=True),
        renamed("measured_cp", "tip_pose"),
        renamed("measured_cv", "tip_twist"),
        renamed("measured_cf", "tip_wrench"),
        Port("operating_state", "operating_state", "crtk_msgs/msg/OperatingState", Direction.STATE, RELIABLE,
             crtk=True),
    )


#: The CRTK interface of the planar model, after the plant's own ports in the table.
CRTK_PORTS = _crtk_ports(JOINT_NAMES, {p.name: p for p in PORTS})
PORTS += CRTK_PORTS

#: Not the contract's: rclpy publishes every node's parameter changes on /parameter_events (reliable,
#: keep last 1000). The plant records its own runtime changes there, so that resim makes them again.
PARAMETER_EVENTS = Port("parameter_events", "/parameter_events", "rcl_interfaces/msg/ParameterEvent",
                        Direction.PARAMETERS, Qos(depth=1000))

#: The node parameters that set a drive limit at runtime: the DriveLimits field each one sets (same units).
LIMIT_PARAMETERS = {"max_speed": "max_speed_m_s", "max_accel": "max_accel_m_s2",
                    "max_rotation_speed": "max_rotation_speed_rad_s", "max_rotation_accel": "max_rotation_accel_rad_s2"}


#: The node parameters that change the link at runtime (s, s, probability): the direction
#: (`link:`'s commands or outputs) and the LinkDirection field each one sets.
LINK_PARAMETERS = {
    "link_command_delay": ("commands", "delay_s"), "link_command_jitter": ("commands", "jitter_s"),
    "link_command_loss": ("commands", "loss"),
    "link_output_delay": ("outputs", "delay_s"), "link_output_jitter": ("outputs", "jitter_s"),
    "link_output_loss": ("outputs", "loss"),
}


#: The runtime parameters whose changes resim makes again, at the step they acted from; the plant's
#: loop makes them itself, before the commands of that step.
RESIMULATED_PARAMETERS = ("publish_rate", "command_timeout", *LIMIT_PARAMETERS, *LINK_PARAMETERS)


def set_physics_parameter(plant: Plant, name: str, value: float) -> None:
    """Make a runtime node parameter's change that alters the motion (a drive limit, or
    command_timeout in s) on plant from its next step; other names (rates, pacing) change nothing."""
    if name == "command_timeout":
        plant.set_command_timeout(value)
    elif name in LIMIT_PARAMETERS:
        plant.set_limits(**{LIMIT_PARAMETERS[name]: value})


#: The spatial model's commands about the axis (after the insertion's in its table).
ROTATION_PORTS: tuple[Port, ...] = (
    _float64_port("rotation_position_cmd", "rotation/position_cmd", "position_rad", RotationMode.POSITION),
    _float64_port("rotation_velocity_cmd", "rotation/velocity_cmd", "velocity_rad_s", RotationMode.VELOCITY),
    _float64_port("rotation_torque_cmd", "rotation/torque_cmd", "torque_nm", RotationMode.TORQUE),
)
#: The bending section's angle commands by joint (after the drive's commands in the table).
BEND_PORTS: dict[str, Port] = {
    BEND_JOINT: _float64_port("bend_cmd", "tube/bend_cmd", "angle_rad", BendMode.POSITION),
    BEND_PLANE_JOINT: _float64_port("bend_plane_cmd", "tube/bend_plane_cmd", "plane_rad", BendMode.PLANE_POSITION),
}
_BY_NAME = {port.name: port for port in PORTS + ROTATION_PORTS + tuple(BEND_PORTS.values())}
#: The ports that carry one value per joint.
_JOINT_PORTS = ("joint_commands", "joint_states", "servo_jp", "servo_jv", "servo_jf", "move_jp", "measured_js",
                "setpoint_js", "ground_truth_joint_states")


@functools.lru_cache(maxsize=None)
def _joint_versions(joints: tuple[str, ...]) -> dict[str, Port]:
    """The versions of _JOINT_PORTS for a plant with these joints (same names, topics, types, QoS)."""
    drive = tuple(joint for joint in joints if joint not in BEND_JOINT_NAMES)
    bent = len(drive) < len(joints)
    drive_values = _spatial_joint_states if drive == SPATIAL_JOINT_NAMES else _joint_states
    versions = {
        "joint_commands": replace(_BY_NAME["joint_commands"], command=lambda data: joint_command(data, joints)),
        "joint_states": replace(_BY_NAME["joint_states"], layout=lambda n: cdr.joint_state(joints, FRAME_ID),
                                values=_with_bend(drive_values, len(drive)) if bent else drive_values,
                                columns=joint_columns(joints)),
    }
    crtk = {p.name: p for p in _crtk_ports(joints, {**_BY_NAME, **versions})}
    versions.update((name, crtk[name]) for name in _JOINT_PORTS if name in crtk)
    if bent:
        versions["setpoint_js"] = replace(versions["setpoint_js"], values=_bent_setpoint_js)
    versions["ground_truth_joint_states"] = ground_truth([versions["joint_states"]])[0]
    return versions


def port(name: str) -> Port:
    """The port called name, the planar model's version (KeyError naming the known ones otherwise)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no port {name!r}; the plant has {', '.join(_BY_NAME)}") from None


def ports(*directions: Direction, spatial: bool = False, bend: tuple[str, ...] = ()) -> tuple[Port, ...]:
    """The ports of the planar or spatial model (with these bending joints) with one of these
    directions, in table order."""
    return tuple(p for p in model_ports(spatial, bend) if p.direction in directions)


def owns_clock(time_mode: str) -> bool:
    """Whether the plant publishes /clock in this time mode (else it follows another node's)."""
    return time_mode != "external"


@functools.lru_cache(maxsize=None)
def model_ports(spatial: bool, bend: tuple[str, ...] = ()) -> tuple[Port, ...]:
    """Every port of the planar model (`PORTS`) or of the spatial one (the rotation commands after
    the insertion's, joint_states and joint_commands with both joints), with a bending section's
    joints (`bend`: core.plant.bend_joints) their commands after the drive's and their values after
    the drive joints', in table order."""
    if not spatial and not bend:
        return PORTS
    versions = _joint_versions((SPATIAL_JOINT_NAMES if spatial else JOINT_NAMES) + tuple(bend))
    chosen: list[Port] = []
    for p in PORTS:
        chosen.append(versions.get(p.name, p))
        if p.name == "force_cmd":
            chosen += (ROTATION_PORTS if spatial else ()) + tuple(BEND_PORTS[joint] for joint in bend)
    return tuple(chosen)


#: The bending joints a plant may have: none, the angle, the angle and the plane.
BEND_JOINT_CHOICES = ((), BEND_JOINT_NAMES[:1], BEND_JOINT_NAMES)


def port_versions(name: str) -> tuple[Port, ...]:
    """The planar model's port called name and, where they differ, its versions for the spatial
    model and for plants with a bending section (each once)."""
    found = port(name)
    if name not in _JOINT_PORTS:
        return (found,)
    versions = [found]
    for spatial in (False, True):
        for bend in BEND_JOINT_CHOICES[0 if spatial else 1:]:
            version = _joint_versions((SPATIAL_JOINT_NAMES if spatial else JOINT_NAMES) + bend).get(name)
            if version is not None and version not in versions:
                versions.append(version)
    return tuple(versions)


def every_port_version() -> tuple[Port, ...]:
    """Every version of every port of any plant, the planar model's first where they differ."""
    return tuple(version for p in model_ports(True, BEND_JOINT_NAMES) for version in port_versions(p.name))


def ports_for(time_mode: str, joint_states_sensor_data: bool = False, spatial: bool = False,
              crtk: bool = True, bend: tuple[str, ...] = ()) -> tuple[Port, ...]:
    """The ports a plant of the planar or spatial model (with these bending joints) in this time
    mode has: the clock either out or in; joint_states with SENSOR_DATA QoS if asked; the CRTK
    ports unless crtk is false."""
    excluded = "external_clock" if owns_clock(time_mode) else "clock"
    chosen = tuple(p for p in model_ports(spatial, bend) if p.name != excluded and (crtk or not p.crtk))
    if joint_states_sensor_data:
        chosen = tuple(replace(p, qos=SENSOR_DATA) if p.name == "joint_states" else p for p in chosen)
    return chosen


def relative_topic(recorded: str, port_: Port) -> Optional[str]:
    """The namespace under which `recorded` is port_'s topic ('' at the root), or None (also for a
    ground-truth topic, ground_truth/..., which is not a measured port's under a namespace)."""
    if port_.topic.startswith("/"):
        return "" if recorded == port_.topic else None
    suffix = "/" + port_.topic
    if not recorded.endswith(suffix):
        return None
    namespace = recorded[: -len(suffix)]
    return None if namespace.rsplit("/", 1)[-1] == GROUND_TRUTH_NAMESPACE else namespace


class OutputEncoder:
    """Serializes the fixed-shape outputs of a plant of n_nodes (each port's layout built once)
    of the planar or spatial model, with these bending joints."""

    def __init__(self, n_nodes: int, spatial: bool = False, bend: tuple[str, ...] = ()):
        self._layouts = {p.name: p.layout(n_nodes) for p in model_ports(spatial, bend) if p.values is not None}

    def encode(self, port_: Port, out: StepOutput) -> bytes:
        """port_'s message for out, stamped with out.time_s."""
        return self._layouts[port_.name].encode(port_.values(out), out.time_s)

    def encode_values(self, port_: Port, values: np.ndarray, stamp_s: float) -> bytes:
        """port_'s message of values (in its layout's order), stamped stamp_s (s)."""
        return self._layouts[port_.name].encode(values, stamp_s)
