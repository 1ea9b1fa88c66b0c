"""What the plant records: its inputs (every command, as the loop took it, and every change of a
runtime parameter, on /parameter_events) and its outputs (at the publish rate, whoever listens),
stamped with simulated time, plus a `flex_instrument_sim`
metadata record (the scenario and the rates) from which `resim` rebuilds the plant. The channels
are the interface table's ports. A running plant records through a writer process
(ring_bytes: recording_process.py); offline recorders through a BagWriter.
`write_paper_recording` makes such a recording offline."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence, Union

import yaml

from ..core.config import DEFAULT_SCENARIO, DriveLimits, Scenario, load_scenario
from ..core.plant import Plant, bend_joints
from ..interface.cdr import nanoseconds
from ..interface.impairments import impaired_outputs
from ..interface.step_record import StepRecord
from ..interface.table import PARAMETER_EVENTS, Direction, OutputEncoder, Port, port, ports, ports_for
from ..physics import DriveMode, StepOutput
from .reader import METADATA_NAME
from .recording_process import Outputs, RecordingProcess
from .writer import BagWriter, Topic


def recorded_limits(spatial: bool) -> tuple[str, ...]:
    """The drive limits (DriveLimits fields) a recording keeps, which the node can change."""
    insertion = ("max_speed_m_s", "max_accel_m_s2")
    return insertion + ("max_rotation_speed_rad_s", "max_rotation_accel_rad_s2") if spatial else insertion


class PlantRecorder:
    """Records one plant run into an MCAP file (see module doc)."""

    def __init__(self, path: str, scenario: Scenario, physics_rate_hz: float, publish_rate_hz: float, time_mode: str,
                 namespace: str = "", command_timeout_s: float = 0.5, limits: Optional[DriveLimits] = None,
                 plant_ports: Optional[Sequence[Port]] = None, ring_bytes: Optional[int] = None):
        """limits: the drive's limits at the start (default: the scenario's), recorded for resim;
        plant_ports: the plant's ports (default: those of time_mode without CRTK's), whose QoS is recorded;
        ring_bytes: record through a writer process with a ring of this size (in realtime mode a
        message that finds it full is dropped and counted, otherwise the loop waits for room), or
        None: through a BagWriter in this process."""
        limits = scenario.limits if limits is None else limits
        metadata = {METADATA_NAME: {
            "scenario_yaml": yaml.safe_dump(scenario.data, sort_keys=False),
            "physics_rate_hz": repr(float(physics_rate_hz)),
            "publish_rate_hz": repr(float(publish_rate_hz)),
            "time_mode": time_mode,
            "command_timeout_s": repr(float(command_timeout_s)),
            **{name: repr(float(getattr(limits, name))) for name in recorded_limits(scenario.spatial)},
        }}
        spatial, bend = scenario.spatial, bend_joints(scenario)
        self._encoder = OutputEncoder(scenario.instrument.n_nodes, spatial, bend)
        # The clock the plant follows in external mode is another node's: not recorded.
        chosen = ports_for(time_mode, spatial=spatial, crtk=False, bend=bend) if plant_ports is None else plant_ports
        # With sensors or a link the measured outputs are written as they reach the controller
        # (`write`), the exact ones beside them on ground_truth/... (from each step's outputs).
        truth = ports(Direction.GROUND_TRUTH, spatial=spatial, bend=bend) if scenario.impaired else ()
        recorded = [p for p in chosen if p.direction not in (Direction.CLOCK_IN, Direction.GROUND_TRUTH)] + \
            list(truth) + [PARAMETER_EVENTS]
        topics = [Topic(p.full_topic(namespace), p.type_name, (p.qos,)) for p in recorded]
        names = {r.name for r in recorded}
        measured = {p.name for p in impaired_outputs(spatial, bend)} if scenario.impaired else set()
        self._outputs = [p for p in ports(Direction.OUTPUT, Direction.GROUND_TRUTH, spatial=spatial, bend=bend)
                         if p.name in names and p.name not in measured]
        self.writer: Union[BagWriter, RecordingProcess]
        if ring_bytes is None:
            self.writer = BagWriter(path, metadata)
            self._channels = {p.name: self.writer.add_topic(topic) for p, topic in zip(recorded, topics)}
            self._record = None
        else:
            self._channels = {p.name: index for index, p in enumerate(recorded)}
            self._record = StepRecord.like(Plant(scenario, 1.0 / physics_rate_hz).output())  # with the plant's fields
            outputs = Outputs(scenario.instrument.n_nodes, self._record,
                              tuple((p, self._channels[p.name]) for p in self._outputs), bend)
            self.writer = RecordingProcess(path, metadata, topics, ring_bytes, drop_when_full=time_mode == "realtime",
                                           outputs=outputs)

    def write(self, port: Port, data: bytes, time_s: float) -> None:
        """Record serialized bytes on one of the plant's ports at time_s (plant time, s)."""
        self.writer.write(self._channels[port.name], nanoseconds(time_s), data)

    def outputs(self, out: StepOutput) -> None:
        """Record every fixed-shape output at out.time_s (through a writer process: out's bytes,
        which it serializes)."""
        if self._record is not None:
            self.writer.write_outputs(nanoseconds(out.time_s), self._record.pack(out))
            return
        for output in self._outputs:
            self.write(output, self._encoder.encode(output, out), out.time_s)

    def close(self) -> None:
        self.writer.close()


def write_paper_recording(path: Path, seconds: float = 100.0, rate_hz: float = 1000.0,
                          scenario: Optional[Scenario] = None) -> None:
    """A recording as the plant writes it, made offline (no ROS): a scenario (default: the
    packaged default, the paper's insertion) driven by its profile's positions for `seconds` of
    simulated time, every output at rate_hz (Hz, physics at 1 kHz), one position command per
    output. ValueError if the profile sets anything but a position."""
    scenario = scenario or load_scenario(DEFAULT_SCENARIO)
    plant = Plant(scenario, 1e-3)
    recorder = PlantRecorder(str(path), scenario, 1000.0, rate_hz, "fast")
    every = max(1, round(1000.0 / rate_hz))
    position_cmd = port("position_cmd")
    try:
        recorder.outputs(plant.output())
        while plant.time_s < seconds - 1e-9:
            if plant.steps % every == 0:
                setpoint = scenario.drive.setpoint(plant.time_s)
                if setpoint.mode is not DriveMode.POSITION:
                    raise ValueError(f"{scenario.name}: its profile sets a {setpoint.mode.value} at {plant.time_s:g} s; "
                                     "write_paper_recording commands positions only")
                recorder.write(position_cmd, position_cmd.layout(0).encode([setpoint.value]), plant.time_s)
                plant.command(DriveMode.POSITION, setpoint.value)
            plant.step()
            if plant.steps % every == 0:
                recorder.outputs(plant.output())
    finally:
        recorder.close()
