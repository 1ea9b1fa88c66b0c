"""Scenario files: YAML in, a validated `Scenario` of typed physics objects out.

Validation happens once, here: an unknown key, a missing key, a wrong type or a value out of range
raises `ConfigError` naming the file, the key, the value and what is allowed; a section set to
null is absent where it is optional and refused where it is required (`SCENARIO_SECTIONS`). A file
may start from another with `extends: other.yaml` (a path relative to it, else a packaged
scenario's name); mappings are merged key by key, everything else is replaced.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import sys
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np
import yaml

from ..physics import (
    PAPER_MATERIALS,
    Arc,
    Bezier,
    ConstantForceProfile,
    ConstantTipForce,
    ConstantVelocityProfile,
    ContactLaw,
    FrictionLaw,
    FrictionModel,
    Helix,
    HoldProfile,
    InitialShape,
    InitialState,
    InsertionProfile,
    Instrument,
    InstrumentInTube,
    Line,
    ProfileSequence,
    RotationProfile,
    RotationSineProfile,
    SampledProfile,
    SineProfile,
    SolverSettings,
    TipSpring,
    TorqueProfile,
    Tube,
    TubeError,
    WireSection,
)
from ..physics.contact import DEFAULT_FRICTION_BLEND_M
from ..physics.segments import BendingSection
from ..physics.drive import BendProfile, TipLoad, chain_positions, chain_rotations
from ..physics.model import DEFAULT_MATERIAL_DAMPING_S
from ..physics.spatial import SpatialInstrumentInTube, SpatialSection, SpatialTipLoad
from ..physics.spatial.section import DEFAULT_POISSON_RATIO

PACKAGE = "flex_instrument_sim"
DEFAULT_SCENARIO = "insertion_arc_mu0.yaml"


class _Loader(yaml.SafeLoader):
    """Safe YAML with YAML 1.2 floats: `1.0e6` and `1e-4` are numbers, not text."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|[0-9][0-9_]*[eE][-+]?[0-9]+|\.[0-9_]+(?:[eE][-+]?[0-9]+)?)$"),
    list("-+0123456789."),
)


class ConfigError(ValueError):
    """A scenario that cannot be used; the message names the file and the key."""


class InstrumentModel(str, Enum):
    """instrument.model: the planar beam of the paper, or the spatial beam (MODEL.md §9)."""

    PLANAR = "planar"
    SPATIAL = "spatial"


#: How a planar scenario's refusal of a spatial-only input ends.
SPATIAL_NEEDED = "this needs instrument.model: spatial"


_REQUIRED = object()


class _Section:
    """One mapping of the file, read key by key; `close` refuses keys nobody asked for."""

    def __init__(self, data: Any, path: str, source: str):
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: {path or 'the file'} must be a mapping, got {show_value(data)}")
        self.data, self.path, self.source = data, path, source
        self.used: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self._key(key)} {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise self.error(key, "is missing")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _REQUIRED, *, low: float = -math.inf, high: float = math.inf,
               low_open: bool = False, high_open: bool = False) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"= {show_value(value)} must be a number")
        value = float(value)
        too_low = value <= low if low_open else value < low
        too_high = value >= high if high_open else value > high
        if not math.isfinite(value) or too_low or too_high:
            lo = f"{'(' if low_open else '['}{low:g}"
            hi = f"{high:g}{')' if high_open else ']'}"
            raise self.error(key, f"= {value:g} is out of range: allowed {lo}, {hi}")
        return value

    def integer(self, key: str, default: Any = _REQUIRED, *, low: int, high: int) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"= {show_value(value)} must be a whole number")
        if not low <= value <= high:
            raise self.error(key, f"= {value} is out of range: allowed [{low}, {high}]")
        return value

    def choice(self, key: str, options: tuple[str, ...], default: Any = _REQUIRED) -> str:
        value = self.raw(key, default)
        if value not in options:
            raise self.error(key, f"= {show_value(value)} is not one of {', '.join(options)}")
        return value

    def flag(self, key: str, default: Any = _REQUIRED) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"= {show_value(value)} must be true or false")
        return value

    def text(self, key: str, default: Any = _REQUIRED) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"= {show_value(value)} must be text")
        return value

    def vector(self, key: str, shapes: tuple[str, ...], unit: str) -> tuple[float, ...]:
        """A list of numbers of one of the shapes named ("[x, y]", "[x, y, z]": as many as names)."""
        value = self.raw(key)
        sizes = [shape.count(",") + 1 for shape in shapes]
        if not (isinstance(value, list) and len(value) in sizes and all(_is_number(v) for v in value)):
            raise self.error(key, f"= {show_value(value)} must be {' or '.join(shapes)} in {unit}")
        return tuple(float(v) for v in value)

    def section(self, key: str, default: Any = _REQUIRED) -> Optional["_Section"]:
        """A sub-mapping; an optional one (default None) given as null is absent, a required one
        may not be null."""
        value = self.raw(key, default)
        if value is None and default is _REQUIRED:
            raise self.error(key, "is required and may not be null")
        return None if value is None else _Section(value, self._key(key), self.source)

    def items(self, key: str) -> list["_Section"]:
        value = self.raw(key)
        if not isinstance(value, list) or not value:
            raise self.error(key, f"= {show_value(value)} must be a non-empty list")
        return [_Section(item, f"{self._key(key)}[{i}]", self.source) for i, item in enumerate(value)]

    def only_key(self, options: tuple[str, ...]) -> tuple[str, "_Section"]:
        """A one-key mapping such as `{line: {...}}`: which key, and its body."""
        if len(self.data) != 1 or next(iter(self.data)) not in options:
            raise ConfigError(f"{self.source}: {self.path} must have exactly one of {', '.join(options)}, "
                              f"got {show_value(self.data)}")
        key = next(iter(self.data))
        return key, self.section(key)

    def close(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            allowed = ", ".join(sorted(self.used)) or "none"
            raise ConfigError(f"{self.source}: unknown key {self._key(unknown[0])} (allowed here: {allowed})")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def show_value(value: Any) -> str:
    """A value as the messages show it: its repr, cut at 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass(frozen=True)
class DriveLimits:
    """Limits on the drive and how it follows commands (`core.plant.CommandShaper`): speed in
    m/s, acceleration in m/s^2, jerk in m/s^3, insertion range in m, the largest axial force in N
    and how fast a commanded force is reached in N/s; stream_smoothing_s (s) is the time constant
    of the weights of the parabola fitted to streamed position commands (a stream stands still
    once its value has not changed for twice that), response_time_s (s) the shortest move to a new
    goal. The loader's default for max_insertion_m is the guided reach of the instrument in its
    tube (`_drive`)."""

    max_insertion_m: float
    max_speed_m_s: float = 0.1
    max_accel_m_s2: float = 1.0
    #: full acceleration within 10 ms, one period of a 100 Hz stream
    max_jerk_m_s3: float = 100.0
    min_insertion_m: float = -0.1
    max_force_n: float = 1.0
    #: max_force within 0.1 s
    max_force_rate_n_s: float = 10.0
    #: two commands of a 100 Hz stream, twenty of a 1 kHz one: a 1 Hz, 10 mm sine followed within 0.14 mm
    stream_smoothing_s: float = 0.02
    #: corrections spread over three 100 Hz periods: 0.12 mN of ripple on a streamed ramp, 0.31 as fast as can be
    response_time_s: float = 0.03
    #: the spatial model's drive about the axis: the largest speed (rad/s), acceleration (rad/s^2)
    #: and torque (N m)
    max_rotation_speed_rad_s: float = math.radians(360.0)
    #: full rotation speed within 0.1 s
    max_rotation_accel_rad_s2: float = math.radians(3600.0)
    max_torque_nm: float = 0.01

    def rotation_axis(self) -> "DriveLimits":
        """The limits of the drive about the axis, in the insertion's fields (rad for m, N m for
        N), for a second `CommandShaper`: no range, the speed and acceleration limits above, jerk
        and torque rate with the insertion's time constants (full acceleration within
        max_accel / max_jerk, full torque within max_force / max_force_rate), the same stream
        smoothing and response time."""
        return DriveLimits(
            max_insertion_m=math.inf, min_insertion_m=-math.inf,
            max_speed_m_s=self.max_rotation_speed_rad_s, max_accel_m_s2=self.max_rotation_accel_rad_s2,
            max_jerk_m_s3=self.max_rotation_accel_rad_s2 * self.max_jerk_m_s3 / self.max_accel_m_s2,
            max_force_n=self.max_torque_nm, max_force_rate_n_s=self.max_torque_nm * self.max_force_rate_n_s / self.max_force_n,
            stream_smoothing_s=self.stream_smoothing_s, response_time_s=self.response_time_s,
            max_rotation_speed_rad_s=self.max_rotation_speed_rad_s,
            max_rotation_accel_rad_s2=self.max_rotation_accel_rad_s2, max_torque_nm=self.max_torque_nm,
        )


@dataclass(frozen=True)
class SensorSpec:
    """One measured quantity (`sensors:`; units those of the quantity: m, rad, m/s, rad/s, N, N m):
    Gaussian white noise of noise_std, a constant bias, a random-walk drift of drift_std per
    square root of a second, saturation to range (low, high; None: none), rounding to multiples of
    quantization (0: none) and the sensor's own delay latency_s (s). All 0 / None: exact."""

    noise_std: float = 0.0
    quantization: float = 0.0
    bias: float = 0.0
    drift_std: float = 0.0
    range: Optional[tuple[float, float]] = None
    latency_s: float = 0.0

    @property
    def on(self) -> bool:
        return self != SensorSpec()


@dataclass(frozen=True)
class WrenchSensor:
    """The wrench sensors (proximal/wrench but its drive force x, and tip/wrench): white noise of
    force_noise_std (N) and torque_noise_std (N m) per component, latency_s (s)."""

    force_noise_std: float = 0.0
    torque_noise_std: float = 0.0
    latency_s: float = 0.0

    @property
    def on(self) -> bool:
        return self != WrenchSensor()


#: The measured quantities of `sensors:`, each a SensorSpec (tip_orientation: noise_std in rad of a
#: small random rotation, and latency_s).
SENSED_QUANTITIES = ("joint_position", "joint_velocity", "joint_effort", "tip_position", "tip_orientation")


@dataclass(frozen=True)
class Sensors:
    """`sensors:`: one seed for every random draw of the sensors and the link, and each quantity's
    sensor (SENSED_QUANTITIES, wrench); absent: exact."""

    seed: int = 0
    joint_position: SensorSpec = SensorSpec()
    joint_velocity: SensorSpec = SensorSpec()
    joint_effort: SensorSpec = SensorSpec()
    tip_position: SensorSpec = SensorSpec()
    tip_orientation: SensorSpec = SensorSpec()
    wrench: WrenchSensor = WrenchSensor()

    @property
    def on(self) -> bool:
        return self.wrench.on or any(getattr(self, name).on for name in SENSED_QUANTITIES)


@dataclass(frozen=True)
class BurstLoss:
    """A Gilbert-Elliott channel: the probability per message of entering the bad state (where
    every message is lost) and of leaving it (mean burst length 1/exit messages)."""

    enter: float = 0.0
    exit: float = 1.0


@dataclass(frozen=True)
class LinkDirection:
    """One direction of the link, in simulated time: each message delayed by delay_s plus a normal
    jitter of std jitter_s (the total never below 0; no overtaking unless reorder), lost with
    probability loss, and in bursts (burst_loss)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    burst_loss: BurstLoss = BurstLoss()
    reorder: bool = False

    @property
    def on(self) -> bool:
        return self != LinkDirection()


@dataclass(frozen=True)
class Link:
    """`link:`: controller -> plant (commands) and plant -> controller (outputs)."""

    commands: LinkDirection = LinkDirection()
    outputs: LinkDirection = LinkDirection()


@dataclass(frozen=True)
class Scenario:
    """One validated scenario: the model's parts, its drive input and how often to record."""

    name: str
    description: str
    source: str
    instrument: Instrument
    material_damping_s: float
    tube: Tube
    contact: ContactLaw
    friction: FrictionLaw
    drive: ProfileSequence
    limits: DriveLimits
    tip_load: Union[TipLoad, SpatialTipLoad]
    initial: InitialState
    solver: SolverSettings
    record_every_n_steps: int = 10
    #: The validated mapping it was built from (after `extends` and overrides), for provenance.
    data: dict = field(default_factory=dict, compare=False, repr=False)
    #: instrument.model; for SPATIAL, tip_load is a SpatialTipLoad or a TipSpring with a 3-D anchor
    model: InstrumentModel = InstrumentModel.PLANAR
    #: instrument.poisson_ratio (G = E / (2 (1 + nu)))
    poisson_ratio: float = DEFAULT_POISSON_RATIO
    #: EA, EI, EI, GJ of the spatial model (GJ from the Poisson ratio or section.torsional_stiffness_nm2)
    spatial_section: Optional[SpatialSection] = None
    #: `sensors:` and `link:` (absent: exact, instantaneous, never lost)
    sensors: Sensors = Sensors()
    link: Link = Link()
    #: Whether the file has a `sensors:` or `link:` section (even one that changes nothing): the
    #: plant then measures its outputs and passes both directions through the link, whose
    #: delays and losses may change at runtime.
    impaired: bool = False
    #: the tube's steerable bending section (tube.segments holds it at its angle_deg), if it has one
    bending: Optional[BendingSection] = None
    #: its angle over the run (`tube_profile:`), if given
    tube_profile: Optional[BendProfile] = None

    @property
    def duration_s(self) -> float:
        return self.drive.duration_s

    @property
    def spatial(self) -> bool:
        """Whether it is of the spatial model (a drive about the axis, 3-D outputs)."""
        return self.model is InstrumentModel.SPATIAL

    def driven_by(self, profile: SampledProfile) -> "Scenario":
        """This scenario with a sampled insertion as its whole drive input, starting at the first
        sample (initial.insertion_m; the initial shape stays). `data` keeps the mapping it was
        loaded from. ConfigError naming the first sample outside the insertion range."""
        low, high = self.limits.min_insertion_m, self.limits.max_insertion_m
        outside = np.flatnonzero((profile.insertion_m < low - 1e-9) | (profile.insertion_m > high + 1e-9))
        if outside.size:
            i = outside[0]
            raise ConfigError(f"{self.source}: the sampled insertion reaches {profile.insertion_m[i]:g} m at "
                              f"{profile.time_s[i]:g} s (sample {i}), outside the insertion range: allowed "
                              f"[{low:g}, {high:g}] m (drive.min_insertion_m .. drive.max_insertion_m)")
        initial = dataclasses.replace(self.initial, insertion_m=float(profile.insertion_m[0]))
        held = self.drive.held_rotation_rad[:1]  # the spatial model: the angle stays where it starts
        return dataclasses.replace(self, drive=ProfileSequence((profile,), held), initial=initial)

    def build_model(self) -> Union[InstrumentInTube, SpatialInstrumentInTube]:
        """The model instrument.model names: the planar InstrumentInTube or the spatial one."""
        model = SpatialInstrumentInTube if self.model is InstrumentModel.SPATIAL else InstrumentInTube
        options = {"section": self.spatial_section} if self.model is InstrumentModel.SPATIAL else {}
        return model(
            self.instrument, self.tube, self.contact, self.friction,
            tip_load=self.tip_load, solver=self.solver, initial=self.initial,
            material_damping_s=self.material_damping_s, bending=self.bending, **options,
        )


# -- sections -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _InstrumentSetup:
    instrument: Instrument
    damping_s: float
    model: InstrumentModel
    poisson_ratio: float
    spatial_section: SpatialSection


def _instrument(sec: _Section) -> _InstrumentSetup:
    model = InstrumentModel(sec.choice("model", tuple(m.value for m in InstrumentModel), InstrumentModel.PLANAR.value))
    poisson = sec.number("poisson_ratio", DEFAULT_POISSON_RATIO, low=-1.0, high=0.5, low_open=True)
    torsion: Optional[float] = None
    length = sec.number("length_m", low=0.0, high=100.0, low_open=True)
    elements = sec.integer("elements", low=1, high=2000)
    diameter = sec.number("diameter_m", low=0.0, high=0.1, low_open=True)
    if sec.has("material"):
        name = sec.choice("material", tuple(PAPER_MATERIALS))
        section = WireSection.round_wire(PAPER_MATERIALS[name], diameter)
    else:
        props = sec.section("section")
        section = WireSection(
            axial_stiffness_n=props.number("axial_stiffness_n", low=0.0, low_open=True),
            bending_stiffness_nm2=props.number("bending_stiffness_nm2", low=0.0, low_open=True),
            mass_per_length_kg_m=props.number("mass_per_length_kg_m", low=0.0, low_open=True),
            rotary_inertia_kg_m=props.number("rotary_inertia_kg_m", low=0.0, low_open=True),
            diameter_m=diameter,
        )
        if props.raw("torsional_stiffness_nm2", None) is not None:  # optional: else GJ from the Poisson ratio
            torsion = props.number("torsional_stiffness_nm2", low=0.0, low_open=True)
        props.close()
    scale = sec.number("stiffness_scale", 1.0, low=0.0, high=1e6, low_open=True)
    section = section.scaled_stiffness(scale)
    spatial = SpatialSection.round_wire(section, poisson)
    if torsion is not None:
        spatial = dataclasses.replace(spatial, torsional_stiffness_nm2=torsion * scale)
    damping = sec.number("material_damping_s", DEFAULT_MATERIAL_DAMPING_S, low=0.0, high=1.0)
    sec.close()
    return _InstrumentSetup(Instrument(length, elements, section), damping, model, poisson, spatial)


def _plane_rad(body: _Section) -> float:
    return math.radians(body.number("plane_deg", 0.0, low=-360.0, high=360.0))


def _bending(body: _Section, index: int, outer_offset_m: float) -> BendingSection:
    """A `bending:` segment: its limits hold its angle, and at every angle within them its radius
    length / angle exceeds the outer offset Db/2."""
    length = body.number("length_m", low=0.0, high=100.0, low_open=True)
    low = body.number("min_angle_deg", -180.0, low=-359.999, high=359.999)
    high = body.number("max_angle_deg", 180.0, low=low, high=359.999)
    angle = body.number("angle_deg", 0.0, low=low, high=high)
    rate = body.number("max_rate_deg_s", 90.0, low=0.0, high=1e5, low_open=True)
    steepest_deg = max(abs(low), abs(high))
    if steepest_deg > 0.0 and not length / math.radians(steepest_deg) > outer_offset_m:
        key = "max_angle_deg" if abs(high) >= abs(low) else "min_angle_deg"
        raise body.error(key, f"= {high if key == 'max_angle_deg' else low:g} bends it to a radius length_m / angle = "
                         f"{length / math.radians(steepest_deg):.4g} m, which must exceed Db/2 = {outer_offset_m:g} m")
    return BendingSection(index, length, math.radians(angle), math.radians(low), math.radians(high), math.radians(rate),
                          _plane_rad(body))


@dataclass(frozen=True)
class _TubeSetup:
    tube: Tube
    #: each segment's own `friction:` section (None where it has none)
    frictions: list[Optional[_Section]]
    bending: Optional[BendingSection]


def _tube(sec: _Section, model: InstrumentModel) -> _TubeSetup:
    inner = sec.number("inner_diameter_m", low=0.0, high=1.0, low_open=True)
    outer = sec.number("outer_diameter_m", low=0.0, high=1.0, low_open=True)
    if not outer > inner:
        raise sec.error("outer_diameter_m", f"= {outer:g} must be larger than inner_diameter_m = {inner:g}")
    segments = []
    frictions: list[Optional[_Section]] = []
    bending: Optional[BendingSection] = None
    for index, item in enumerate(sec.items("segments")):
        kind, body = item.only_key(("line", "arc", "bezier", "helix", "bending"))
        frictions.append(body.section("friction", None))
        if bending is not None and kind in ("bezier", "helix", "bending"):
            raise ConfigError(f"{sec.source}: {item.path} ({kind}) follows the bending section {sec.path}.segments"
                              f"[{bending.segment_index}]: only lines and arcs can move with it")
        if kind == "bending":
            if index == 0:
                raise ConfigError(f"{sec.source}: {item.path} (bending) is the first segment: a bending section needs "
                                  "a segment before it (the entry straight guides the proximal end)")
            bending = _bending(body, index, outer / 2.0)
            if model is InstrumentModel.PLANAR and bending.plane_rad != 0.0:
                raise body.error("plane_deg", f"= {math.degrees(bending.plane_rad):g} turns it out of the XY plane: "
                                 f"{SPATIAL_NEEDED}")
            segments.append(bending.segment_at(bending.angle_rad))
        elif kind == "line":
            segments.append(Line(body.number("length_m", low=0.0, low_open=True)))
        elif kind == "arc":
            angle = body.number("angle_deg", low=-359.999, high=359.999)
            if angle == 0.0:
                raise body.error("angle_deg", "= 0 is not an arc")
            segments.append(Arc(body.number("radius_m", low=0.0, low_open=True), math.radians(angle), _plane_rad(body)))
        elif kind == "helix":
            pitch = body.number("pitch_m", low=-10.0, high=10.0)
            if pitch == 0.0:
                raise body.error("pitch_m", "= 0 is not a helix (a flat turn is an arc)")
            segments.append(Helix(body.number("radius_m", low=0.0, low_open=True), pitch,
                                  body.number("turns", low=0.0, high=1000.0, low_open=True), _plane_rad(body)))
        else:
            points = body.raw("control_points_m")
            if not (isinstance(points, list) and len(points) == 4 and all(
                    isinstance(p, list) and len(p) in (2, 3) and all(_is_number(c) for c in p) for p in points)):
                raise body.error("control_points_m", f"= {show_value(points)} must be four points [x, y] or "
                                 "[x, y, z] in m")
            segments.append(Bezier(tuple(tuple(float(c) for c in p) for p in points)))
        body.close()
    sec.close()
    try:
        tube = Tube(segments, inner / 2.0, outer / 2.0)
    except TubeError as error:
        raise ConfigError(f"{sec.source}: {error}") from None
    if model is InstrumentModel.PLANAR:
        try:
            tube.require_planar()
        except TubeError as error:
            raise ConfigError(f"{sec.source}: {error}; {SPATIAL_NEEDED}") from None
    return _TubeSetup(tube, frictions, bending)


def _contact(sec: _Section) -> ContactLaw:
    law = ContactLaw(
        stiffness_n_m=sec.number("stiffness_n_m", low=0.0, high=1e12, low_open=True),
        damping_n_s_m=sec.number("damping_n_s_m", low=0.0, high=1e6),
    )
    sec.close()
    return law


def _friction(sec: _Section, segments: list[Optional[_Section]]) -> FrictionLaw:
    """The top-level friction section, with the segments' own sections merged key by key over it
    (only the coefficients may change along the tube)."""
    blend = sec.number("friction_blend_m", DEFAULT_FRICTION_BLEND_M, low=0.0, high=1.0, low_open=True)
    law = _friction_law(sec)
    if all(own is None for own in segments):
        return dataclasses.replace(law, blend_m=blend)
    top = {key: value for key, value in sec.data.items() if key != "friction_blend_m"}
    pairs = []
    for own in segments:
        if own is None:
            pairs.append((law.kinetic_coefficient, law.static_coefficient))
            continue
        if own.has("friction_blend_m"):
            raise own.error("friction_blend_m", "belongs to the top-level friction section (one blend for the tube)")
        if own.has("model") and own.data["model"] != top.get("model"):
            raise own.error("model", f"= {show_value(own.data['model'])} differs from the top-level friction section's "
                            f"{show_value(top.get('model'))}: only the coefficients (mu; mu_c, mu_s) may change along the tube")
        merged = _friction_law(_Section(merge(top, own.data), own.path, own.source))
        for key, mine, theirs in (("regularisation_s_m", merged.regularisation_s_m, law.regularisation_s_m),
                                  ("stribeck_speed_m_s", merged.stribeck_speed_m_s, law.stribeck_speed_m_s)):
            if mine != theirs:
                raise own.error(key, f"= {mine:g} differs from the top-level friction section's: only the coefficients "
                                "(mu; mu_c, mu_s) may change along the tube")
        pairs.append((merged.kinetic_coefficient, merged.static_coefficient))
    return dataclasses.replace(law, segment_coefficients=tuple(pairs), blend_m=blend)


def _friction_law(sec: _Section) -> FrictionLaw:
    model = sec.choice("model", ("coulomb", "stribeck"))
    regularisation = sec.number("regularisation_s_m", low=0.0, high=1e9, low_open=True)
    if model == "coulomb":
        mu = sec.number("mu", low=0.0, high=10.0)
        law = FrictionLaw(FrictionModel.COULOMB, mu, mu, 1.0, regularisation)
    else:
        mu_c = sec.number("mu_c", low=0.0, high=10.0)
        mu_s = sec.number("mu_s", low=mu_c, high=10.0)
        speed = sec.number("stribeck_speed_m_s", low=0.0, high=10.0, low_open=True)
        law = FrictionLaw(FrictionModel.STRIBECK, mu_c, mu_s, speed, regularisation)
    sec.close()
    return law


_PHASES: dict[str, Callable[[_Section], Any]] = {
    "insertion": lambda s: InsertionProfile(
        s.number("distance_m", low=0.0, high=100.0, low_open=True),
        s.number("speed_m_s", InsertionProfile.speed_m_s, low=0.0, high=10.0, low_open=True),
        s.number("accel_m_s2", InsertionProfile.accel_m_s2, low=0.0, high=1e3, low_open=True),
    ),
    "sine": lambda s: SineProfile(
        s.number("amplitude_m", SineProfile.amplitude_m, low=0.0, high=1.0),
        s.number("frequency_hz", SineProfile.frequency_hz, low=0.0, high=1e3, low_open=True),
        s.number("cycles", SineProfile.cycles, low=0.0, high=1e6, low_open=True),
    ),
    "hold": lambda s: HoldProfile(s.number("duration_s", low=0.0, high=1e6, low_open=True)),
    "velocity": lambda s: ConstantVelocityProfile(
        s.number("duration_s", low=0.0, high=1e6, low_open=True), s.number("speed_m_s", low=-10.0, high=10.0)
    ),
    "force": lambda s: ConstantForceProfile(
        s.number("duration_s", low=0.0, high=1e6, low_open=True), s.number("force_n", low=-100.0, high=100.0)
    ),
    "rotation": lambda s: RotationProfile(
        _nonzero_radians(s, "angle_deg", 36000.0),
        _radians(s, "speed_deg_s", RotationProfile.speed_rad_s, 36000.0),
        _radians(s, "accel_deg_s2", RotationProfile.accel_rad_s2, 1e6),
    ),
    "rotation_sine": lambda s: RotationSineProfile(
        math.radians(s.number("amplitude_deg", math.degrees(RotationSineProfile.amplitude_rad), low=0.0, high=3600.0)),
        s.number("frequency_hz", RotationSineProfile.frequency_hz, low=0.0, high=1e3, low_open=True),
        s.number("cycles", RotationSineProfile.cycles, low=0.0, high=1e6, low_open=True),
    ),
    "torque": lambda s: TorqueProfile(
        s.number("duration_s", low=0.0, high=1e6, low_open=True), s.number("torque_nm", low=-10.0, high=10.0)
    ),
}
#: The phases that turn the instrument about its axis (spatial model only).
_ROTATION_KINDS = ("rotation", "rotation_sine", "torque")


def _radians(sec: _Section, key: str, default_rad: float, high_deg: float) -> float:
    """A positive rate given in degrees (per s, per s^2) as radians."""
    return math.radians(sec.number(key, math.degrees(default_rad), low=0.0, high=high_deg, low_open=True))


def _nonzero_radians(sec: _Section, key: str, high_deg: float) -> float:
    angle = sec.number(key, low=-high_deg, high=high_deg)
    if angle == 0.0:
        raise sec.error(key, "= 0 is no rotation")
    return math.radians(angle)


def _entrance_straight_m(tube: Tube) -> float:
    """Length of the straight the tube starts with (its leading line segments)."""
    length = 0.0
    for segment in tube.segments:
        if not isinstance(segment, Line):
            break
        length += segment.length_m
    return length


def _drive(sec: _Section, start_m: float, instrument: Instrument, tube: Tube,
           model: InstrumentModel) -> tuple[ProfileSequence, DriveLimits]:
    kinds: list[str] = []
    phases: list[Any] = []
    for item in sec.items("profile"):
        kind, body = item.only_key(tuple(_PHASES))
        if kind in _ROTATION_KINDS and model is InstrumentModel.PLANAR:
            raise ConfigError(f"{sec.source}: {item.path} ({kind}) drives the rotation about the axis: {SPATIAL_NEEDED}")
        kinds.append(kind)
        phases.append(_PHASES[kind](body))
        body.close()
    # The guided proximal node (y = 0, phi = 0) must stay on the entrance straight.
    straight = _entrance_straight_m(tube)
    note = "" if sec.has("max_insertion_m") else (
        f"; max_insertion_m not given: the instrument's length {instrument.length_m:g} m plus the tube's "
        f"{straight:g} m entrance straight, the farthest the guided proximal end can go")
    limits = DriveLimits(
        max_speed_m_s=sec.number("max_speed_m_s", DriveLimits.max_speed_m_s, low=0.0, high=10.0, low_open=True),
        max_accel_m_s2=sec.number("max_accel_m_s2", DriveLimits.max_accel_m_s2, low=0.0, high=1e4, low_open=True),
        max_jerk_m_s3=sec.number("max_jerk_m_s3", DriveLimits.max_jerk_m_s3, low=0.0, high=1e7, low_open=True),
        min_insertion_m=sec.number("min_insertion_m", DriveLimits.min_insertion_m, low=-100.0, high=100.0),
        max_insertion_m=sec.number("max_insertion_m", instrument.length_m + straight, low=-100.0, high=100.0),
        max_force_n=sec.number("max_force_n", DriveLimits.max_force_n, low=0.0, high=1e4, low_open=True),
        max_force_rate_n_s=sec.number("max_force_rate_n_s", DriveLimits.max_force_rate_n_s, low=0.0, high=1e7,
                                      low_open=True),
        stream_smoothing_s=sec.number("stream_smoothing_s", DriveLimits.stream_smoothing_s, low=0.0, high=10.0,
                                      low_open=True),
        response_time_s=sec.number("response_time_s", DriveLimits.response_time_s, low=0.0, high=10.0),
        max_rotation_speed_rad_s=_radians(sec, "max_rotation_speed_deg_s", DriveLimits.max_rotation_speed_rad_s, 1e5),
        max_rotation_accel_rad_s2=_radians(sec, "max_rotation_accel_deg_s2", DriveLimits.max_rotation_accel_rad_s2, 1e7),
        max_torque_nm=sec.number("max_torque_nm", DriveLimits.max_torque_nm, low=0.0, high=100.0, low_open=True),
    )
    low, high = limits.min_insertion_m, limits.max_insertion_m
    if high <= low:
        raise sec.error("max_insertion_m", f"= {high:g} must be larger than min_insertion_m = {low:g}{note}")
    sec.close()
    allowed = f"allowed [{low:g}, {high:g}] m (drive.min_insertion_m .. drive.max_insertion_m{note})"
    if not low <= start_m <= high:
        raise ConfigError(f"{sec.source}: initial.insertion_m = {start_m:g} is outside the insertion range: {allowed}")
    chained = chain_positions(phases, start_m)
    position = start_m
    for index, (kind, phase) in enumerate(zip(kinds, chained)):
        if isinstance(phase, ConstantForceProfile):
            continue  # where a force takes the drive is not known beforehand (chain_positions: it stays)
        if isinstance(phase, ConstantVelocityProfile):
            end = position + phase.speed_m_s * phase.duration_s
        else:
            end = phase.setpoint(phase.duration_s).value
        swing = (position - phase.amplitude_m, position + phase.amplitude_m) if isinstance(phase, SineProfile) else ()
        for reached in (end, *swing):  # the others move one way: their start was checked already
            if not low - 1e-9 <= reached <= high + 1e-9:  # 1 nm for the rounding of sums of phases
                raise ConfigError(f"{sec.source}: drive.profile[{index}] ({kind}) reaches {reached:g} m, outside the "
                                  f"insertion range: {allowed}")
        position = end
    if model is InstrumentModel.PLANAR:
        return ProfileSequence(chained), limits
    return ProfileSequence(*chain_rotations(chained)), limits


_BEND_PHASES: dict[str, Callable[[_Section], tuple]] = {
    "bend": lambda s: ("bend", math.radians(s.number("angle_deg", low=-359.999, high=359.999)),
                       s.number("duration_s", low=0.0, high=1e6, low_open=True)),
    "bend_sine": lambda s: ("bend_sine", math.radians(s.number("amplitude_deg", low=0.0, high=359.999)),
                            s.number("frequency_hz", low=0.0, high=1e3, low_open=True),
                            s.number("cycles", low=0.0, high=1e6, low_open=True)),
    "hold": lambda s: ("hold", s.number("duration_s", low=0.0, high=1e6, low_open=True)),
    "bend_plane": lambda s: ("bend_plane", math.radians(s.number("plane_deg", low=-360.0, high=360.0)),
                             s.number("duration_s", low=0.0, high=1e6, low_open=True)),
}


def _tube_profile(root: _Section, bending: Optional[BendingSection], model: InstrumentModel) -> Optional[BendProfile]:
    """`tube_profile:` (a list of bend, bend_sine, hold and, in the spatial model, bend_plane
    phases) for the bending section: within its angle limits and its max_rate_deg_s."""
    items = root.raw("tube_profile", None)
    if items is None:
        return None
    if bending is None:
        raise root.error("tube_profile", "steers a bending section, and the tube has none (a segment bending: {...})")
    phases = []
    for item in root.items("tube_profile"):
        kind, body = item.only_key(tuple(_BEND_PHASES))
        if kind == "bend_plane" and model is InstrumentModel.PLANAR:
            raise ConfigError(f"{root.source}: {item.path} (bend_plane) turns the section out of the XY plane: "
                              f"{SPATIAL_NEEDED}")
        phases.append(_BEND_PHASES[kind](body))
        body.close()
    profile = BendProfile(bending.angle_rad, tuple(phases), bending.plane_rad)
    low, high, fastest = profile.extremes_rad()
    index = bending.segment_index
    if low < bending.min_angle_rad - 1e-12 or high > bending.max_angle_rad + 1e-12:
        raise root.error("tube_profile", f"reaches {math.degrees(low if low < bending.min_angle_rad else high):g} deg, "
                         f"outside the section's limits: allowed [{math.degrees(bending.min_angle_rad):g}, "
                         f"{math.degrees(bending.max_angle_rad):g}] deg (tube.segments[{index}].bending.min_angle_deg .. "
                         "max_angle_deg)")
    if fastest > bending.max_rate_rad_s * (1.0 + 1e-12):
        raise root.error("tube_profile", f"moves the section at up to {math.degrees(fastest):g} deg/s, faster than its "
                         f"max_rate_deg_s = {math.degrees(bending.max_rate_rad_s):g} (tube.segments[{index}].bending)")
    return profile


def _load_vector(body: _Section, key: str, planar: str, spatial: str, unit: str, model: InstrumentModel) -> tuple[float, ...]:
    """A planar vector, or for the spatial model either that or a 3-D one (refused for the planar)."""
    value = body.raw(key)
    if model is InstrumentModel.PLANAR:
        if isinstance(value, list) and len(value) == 3:
            raise body.error(key, f"= {show_value(value)} is 3-D: {SPATIAL_NEEDED}")
        return body.vector(key, (planar,), unit)
    return body.vector(key, (planar, spatial), unit)


def _tip_load(sec: Optional[_Section], model: InstrumentModel) -> Union[TipLoad, SpatialTipLoad]:
    """The planar model's ConstantTipForce (force [fx, fy], moment about Z) or the spatial model's
    SpatialTipLoad (force [fx, fy] or [fx, fy, fz], moment mz or [mx, my, mz]); a TipSpring."""
    if sec is None:
        return None
    kind, body = sec.only_key(("force", "spring"))
    if kind == "spring":
        anchor = _load_vector(body, "anchor_m", "[x, y]", "[x, y, z]", "m", model)
        load: Union[TipLoad, SpatialTipLoad] = TipSpring(body.number("stiffness_n_m", low=0.0, low_open=True), anchor)
    else:
        force = _load_vector(body, "force_n", "[fx, fy]", "[fx, fy, fz]", "N", model)
        if isinstance(body.raw("moment_nm", None), list):
            moment = _load_vector(body, "moment_nm", "mz", "[mx, my, mz]", "N m", model)
        else:
            moment = (0.0, 0.0, body.number("moment_nm", ConstantTipForce.moment_nm))
        if model is InstrumentModel.SPATIAL:
            load = SpatialTipLoad((*force, 0.0)[:3], moment)
        else:
            load = ConstantTipForce(force, moment[2])
    body.close()
    return load


def _initial(sec: Optional[_Section]) -> InitialState:
    if sec is None:
        return InitialState()
    state = InitialState(
        InitialShape(sec.choice("shape", tuple(s.value for s in InitialShape), InitialState.shape.value)),
        sec.number("insertion_m", InitialState.insertion_m, low=-100.0, high=100.0),
    )
    sec.close()
    return state


def _solver(sec: Optional[_Section]) -> SolverSettings:
    if sec is None:
        return SolverSettings()
    d = SolverSettings()
    settings = SolverSettings(
        time_step_s=sec.number("time_step_s", d.time_step_s, low=1e-7, high=0.1),
        spectral_radius=sec.number("spectral_radius", d.spectral_radius, low=0.0, high=1.0),
        max_iterations=sec.integer("max_iterations", d.max_iterations, low=1, high=1000),
        force_tol_n=sec.number("force_tol_n", d.force_tol_n, low=0.0, high=1.0, low_open=True),
        moment_tol_nm=sec.number("moment_tol_nm", d.moment_tol_nm, low=0.0, high=1.0, low_open=True),
        max_substep_halvings=sec.integer("max_substep_halvings", d.max_substep_halvings, low=0, high=20),
    )
    sec.close()
    return settings


def _sensor(sec: Optional[_Section], orientation: bool = False) -> SensorSpec:
    """One quantity of `sensors:` (tip_orientation: noise_std and latency_s alone)."""
    if sec is None:
        return SensorSpec()
    spec = SensorSpec(noise_std=sec.number("noise_std", 0.0, low=0.0, high=1e6),
                      latency_s=sec.number("latency_s", 0.0, low=0.0, high=10.0))
    if not orientation:
        sensor_range = None
        if sec.raw("range", None) is not None:
            sensor_range = sec.vector("range", ("[low, high]",), "the quantity's units")
            if not sensor_range[0] < sensor_range[1]:
                raise sec.error("range", f"= {list(sensor_range)} must have low < high")
        spec = dataclasses.replace(spec, quantization=sec.number("quantization", 0.0, low=0.0, high=1e6),
                                   bias=sec.number("bias", 0.0, low=-1e6, high=1e6),
                                   drift_std=sec.number("drift_std", 0.0, low=0.0, high=1e6), range=sensor_range)
    sec.close()
    return spec


def _sensors(sec: Optional[_Section]) -> Sensors:
    if sec is None:
        return Sensors()
    seed = sec.integer("seed", 0, low=0, high=2**63 - 1)
    quantities = {name: _sensor(sec.section(name, None), name == "tip_orientation") for name in SENSED_QUANTITIES}
    wrench = WrenchSensor()
    body = sec.section("wrench", None)
    if body is not None:
        wrench = WrenchSensor(body.number("force_noise_std", 0.0, low=0.0, high=1e6),
                              body.number("torque_noise_std", 0.0, low=0.0, high=1e6),
                              body.number("latency_s", 0.0, low=0.0, high=10.0))
        body.close()
    sec.close()
    return Sensors(seed, **quantities, wrench=wrench)


def _link_direction(sec: Optional[_Section]) -> LinkDirection:
    if sec is None:
        return LinkDirection()
    burst = BurstLoss()
    body = sec.section("burst_loss", None)
    if body is not None:
        burst = BurstLoss(body.number("enter", 0.0, low=0.0, high=1.0), body.number("exit", 1.0, low=0.0, high=1.0,
                                                                                    low_open=True))
        body.close()
    direction = LinkDirection(sec.number("delay_s", 0.0, low=0.0, high=100.0),
                              sec.number("jitter_s", 0.0, low=0.0, high=100.0),
                              sec.number("loss", 0.0, low=0.0, high=1.0), burst, sec.flag("reorder", False))
    sec.close()
    return direction


def _link(sec: Optional[_Section]) -> Link:
    if sec is None:
        return Link()
    link = Link(_link_direction(sec.section("commands", None)), _link_direction(sec.section("outputs", None)))
    sec.close()
    return link


# -- files ----------------------------------------------------------------------------------


def merge(base: dict, override: dict) -> dict:
    """Mappings merged key by key (override wins); anything else is replaced. A mapping of whole
    numbers over a list (what `nest` makes of `segments[1]`) merges into those items of the list."""
    merged = dict(base)
    for key, value in override.items():
        old = merged.get(key)
        if isinstance(value, dict) and isinstance(old, list) and value and all(isinstance(i, int) for i in value):
            merged[key] = _merge_items(key, old, value)
        elif isinstance(value, dict) and isinstance(old, dict):
            merged[key] = merge(old, value)
        else:
            merged[key] = value
    return merged


def _merge_items(key: str, items: list, override: dict) -> list:
    """The list with the override's numbered items merged over its own."""
    merged = list(items)
    for index, value in override.items():
        if not 0 <= index < len(merged):
            raise ConfigError(f"override {key}[{index}]: {key} has {len(merged)} items (indices 0 .. {len(merged) - 1})")
        old = merged[index]
        merged[index] = merge(old, value) if isinstance(value, dict) and isinstance(old, dict) else value
    return merged


#: What a scenario file holds, for the messages that refuse anything else.
SCENARIO_SHAPE = "a scenario is a mapping of keys (name:, instrument:, tube:, ...)"


def parse_mapping(path: Path, shape: str = SCENARIO_SHAPE) -> dict:
    """A YAML file's top-level mapping; anything else is refused naming the file, the line and
    the shape expected (`shape`, e.g. SCENARIO_SHAPE)."""
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ConfigError(f"{path}: cannot be read ({error.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        line = raw.count(b"\n", 0, error.start) + 1
        raise ConfigError(f"{path}: is not a text YAML file (byte 0x{raw[error.start]:02x} at offset {error.start}, "
                          f"line {line}, is not UTF-8)") from None
    try:
        loader = _Loader(text)  # checks every character first
    except yaml.reader.ReaderError as error:
        line = text.count("\n", 0, error.position) + 1
        raise ConfigError(f"{path}: is not a text YAML file (character U+{error.character:04X} at offset "
                          f"{error.position}, line {line}, is a control character YAML does not allow)") from None
    try:
        node = loader.get_single_node()
        if node is None:
            raise ConfigError(f"{path}: is empty; {shape}")
        if not isinstance(node, yaml.MappingNode):
            what = "a list" if isinstance(node, yaml.SequenceNode) else f"the single value {show_value(node.value)}"
            raise ConfigError(f"{path}: line {node.start_mark.line + 1}: the top level is {what}; {shape}")
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark
        context = f" ({error.context} at line {error.context_mark.line + 1})" if error.context_mark else ""
        raise ConfigError(f"{path}: not valid YAML at line {mark.line + 1}, column {mark.column + 1}: "
                          f"{error.problem}{context}") from None
    finally:
        loader.dispose()


def _extended(path: Path, parent: str) -> Path:
    """The file `extends: parent` in path names: one relative to path, else a packaged scenario."""
    relative = path.parent / parent
    if relative.is_file():
        return relative.resolve()
    packaged = _packaged(parent)
    if packaged is None:
        raise ConfigError(f"{path}: extends = {parent!r} is neither a file relative to it ({relative}) nor a packaged "
                          f"scenario (in {packaged_config_dir()})")
    return packaged.resolve()


def _read(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    if path in chain:
        raise ConfigError(f"{path}: 'extends' loops back to itself via {' -> '.join(map(str, chain))}")
    data = parse_mapping(path)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends = {show_value(parent)} must be a file name")
    return merge(_read(_extended(path, parent), chain + (path,)), data)


#: The sections of a scenario (mappings, but for tube_profile, a list of phases), in the order they
#: are read, and whether each is required: a required one has keys without a default and may not be
#: null; an optional one left out or set to null is absent (its defaults; for tip_load, no load; for
#: tube_profile, the bending section held at its angle_deg), the way an `extends` file drops one.
SCENARIO_SECTIONS: dict[str, bool] = {
    "instrument": True, "tube": True, "contact": True, "friction": True, "initial": False, "drive": True,
    "tip_load": False, "tube_profile": False, "solver": False, "output": False, "sensors": False, "link": False,
}


def scenario_from_dict(data: dict, source: str = "<scenario>", overrides: Optional[dict] = None) -> Scenario:
    """Validate a scenario given as a mapping (for example, a parsed YAML file)."""
    if overrides:
        data = merge(data, overrides)
    root = _Section(data, "", source)
    name = root.text("name")
    description = root.text("description", "")

    def section(key: str) -> Optional[_Section]:
        return root.section(key, _REQUIRED if SCENARIO_SECTIONS[key] else None)

    setup = _instrument(section("instrument"))
    instrument = setup.instrument
    tube_setup = _tube(section("tube"), setup.model)
    tube = tube_setup.tube
    if not instrument.section.diameter_m < 2.0 * tube.inner_offset_m:
        raise ConfigError(f"{source}: instrument.diameter_m = {instrument.section.diameter_m:g} must be smaller than "
                          f"tube.inner_diameter_m = {2.0 * tube.inner_offset_m:g}: the instrument must fit in the tube")
    contact = _contact(section("contact"))
    friction = _friction(section("friction"), tube_setup.frictions)
    initial = _initial(section("initial"))
    drive, limits = _drive(section("drive"), initial.insertion_m, instrument, tube, setup.model)
    tip_load = _tip_load(section("tip_load"), setup.model)
    tube_profile = _tube_profile(root, tube_setup.bending, setup.model)
    solver = _solver(section("solver"))
    output = section("output")
    every = 10
    if output is not None:
        every = output.integer("every_n_steps", 10, low=1, high=10**6)
        output.close()
    sensors_section, link_section = section("sensors"), section("link")
    impaired = sensors_section is not None or link_section is not None
    sensors, link = _sensors(sensors_section), _link(link_section)
    root.close()
    return Scenario(name, description, source, instrument, setup.damping_s, tube, contact, friction, drive, limits,
                    tip_load, initial, solver, every, data, setup.model, setup.poisson_ratio, setup.spatial_section,
                    sensors, link, impaired, tube_setup.bending, tube_profile)


def load_scenario(path: Union[str, Path], overrides: Optional[dict] = None) -> Scenario:
    """Read and validate a scenario file; a bare name is looked up among the packaged configs."""
    resolved = resolve_config(path)
    return scenario_from_dict(_read(resolved.resolve()), str(resolved), overrides)


_ITEM = re.compile(r"^([^\[\]]+)((?:\[\d+\])*)$")


def key_parts(key: str) -> list[Union[str, int]]:
    """A dotted key's parts, a list index `[i]` as the whole number i:
    `tube.segments[1].arc.friction.mu` is ["tube", "segments", 1, "arc", "friction", "mu"]."""
    parts: list[Union[str, int]] = []
    for part in key.strip().split("."):
        match = _ITEM.match(part)
        if match is None:
            raise ConfigError(f"key {key!r}: {part!r} is neither a name nor a name with list indices (segments[1])")
        parts.append(match.group(1))
        parts.extend(int(i) for i in re.findall(r"\d+", match.group(2)))
    return parts


def nest(key: str, value: Any) -> dict:
    """A dotted key and its value as a nested mapping: `nest("friction.mu", 0.5)` is
    {"friction": {"mu": 0.5}}, the override `friction.mu=0.5`; a list index is a whole-number key
    (`nest("tube.segments[1].arc.angle_deg", 45)` is {"tube": {"segments": {1: {"arc": ...}}}}),
    which `merge` applies to that item of the list."""
    nested: Any = value
    for part in reversed(key_parts(key)):
        nested = {part: nested}
    return nested


def parse_override(text: str) -> dict:
    """`key.sub=value` (value parsed as YAML) as a nested mapping."""
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like key.sub=value")
    key, value = text.split("=", 1)
    try:
        return nest(key, yaml.load(value, Loader=_Loader))
    except yaml.YAMLError:
        raise ConfigError(f"override {text!r}: {value!r} is not a valid YAML value") from None


def value_text(value: Any) -> str:
    """An override's value as the text `parse_override` reads back: text as it is, anything
    else as JSON (which is YAML): 0.3, true, [0.1, 0.2]."""
    return value if isinstance(value, str) else json.dumps(value)


def packaged_config_dir() -> Path:
    """Where the packaged scenarios are: the install's share/ or the source tree."""
    candidates = [Path(sys.prefix) / "share" / PACKAGE / "config", Path(__file__).resolve().parents[2] / "config"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.insert(1, Path(prefix) / "share" / PACKAGE / "config")
    for candidate in candidates:
        if (candidate / DEFAULT_SCENARIO).is_file():
            return candidate
    raise ConfigError(f"the packaged scenarios are not installed (looked in {', '.join(map(str, candidates))})")


def _packaged(name: str) -> Optional[Path]:
    """The packaged scenario of a bare name, with or without .yaml, if there is one."""
    if Path(name).parent != Path("."):
        return None
    folder = packaged_config_dir()
    return next((c for c in (folder / name, folder / f"{name}.yaml") if c.is_file()), None)


def resolve_config(path: Union[str, Path]) -> Path:
    """A scenario path as given, or else the packaged scenario of that name."""
    given = Path(path)
    if given.is_file():
        return given
    packaged = _packaged(str(path))
    if packaged is None:
        raise ConfigError(f"{path}: no such scenario file (nor a packaged one of that name)")
    return packaged
