"""`flex-instrument-sim resim`: the recorded input commands fed into a fresh plant, step for step,
and the result recorded ("the same hand motion, with friction 0.5"), with the runtime changes of
the drive limits, command_timeout and publish_rate made at the steps they were made at (before
that step's commands). With the recording's own config and no changes, the outputs are the recorded ones, bit
for bit. CRTK's state_command is made again too (enable, disable, reset; a pause stopped simulated
time, so there is nothing to make again), and the CRTK outputs are recorded where the recording had
them (operating_state, like diagnostics, is not re-simulated). Resets and pauses made through the
services are not in the recording and are not replayed. Needs no ROS."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

from ..core.config import load_scenario, merge, scenario_from_dict
from ..core.plant import CommandRefused, Plant, steps_per_output
from ..interface.cdr import nanoseconds
from ..interface.impairments import Impairments
from ..interface.table import (LIMIT_PARAMETERS, LINK_PARAMETERS, PARAMETER_EVENTS, RESIMULATED_PARAMETERS, Direction,
                               OutputEncoder, Port, apply_command, apply_state_command, ports, ports_for,
                               relative_topic, set_physics_parameter, state_command)
from .plant_recorder import PlantRecorder, recorded_limits
from .parameter_events import recorded_parameter_changes
from .reader import Recording, RecordingError


def recorded_commands(source: Recording, spatial: bool = False,
                      bend: tuple[str, ...] = ()) -> tuple[str, list[tuple[int, Port, bytes]]]:
    """(the plant's namespace, every recorded command (state_command too) of a plant of the planar or
    spatial model with these bending joints as (log time ns, port, serialized bytes) in time order)."""
    commands: list[tuple[int, Port, bytes]] = []
    namespace = ""
    for topic in source.topics:
        for port in ports(Direction.COMMAND, Direction.STATE_COMMAND, spatial=spatial, bend=bend):
            found = relative_topic(topic, port)
            if found is None:
                continue
            namespace = found
            times, payloads = source.payloads(topic)
            commands += [(nanoseconds(t), port, data) for t, data in zip(times, payloads)]
    commands.sort(key=lambda c: c[0])
    return namespace, commands


def resimulate(source: Recording, out: Path, config: Optional[str] = None, overrides: Optional[dict] = None,
               progress: Optional[Callable[[float], None]] = None) -> int:
    """Re-run source's commands through a fresh plant into out; returns the commands applied."""
    plant_meta = source.plant
    if plant_meta is None:
        raise RecordingError(f"{source.path}: not a recording of the plant (no flex_instrument_sim metadata): "
                             "resim needs its rates and commands")
    if config is not None:
        scenario = load_scenario(config, overrides)
    else:
        data = source.scenario_data()
        scenario = scenario_from_dict(merge(data, overrides or {}), f"{source.path} (recorded scenario)")
    physics_rate = float(plant_meta["physics_rate_hz"])
    publish_rate = float(plant_meta["publish_rate_hz"])
    plant = Plant(scenario, 1.0 / physics_rate, float(plant_meta["command_timeout_s"]))
    # Recordings from before the rotation limits were kept have the insertion's alone.
    plant.set_limits(**{name: float(plant_meta[name]) for name in recorded_limits(scenario.spatial) if name in plant_meta})
    namespace, commands = recorded_commands(source, scenario.spatial, plant.bend_joints)
    changes = recorded_parameter_changes(source)
    end_ns = source.end_ns
    every = steps_per_output(plant.time_step_s, publish_rate)
    # A spatial recording re-simulated with a planar config drops the rotation's limits, as at the start.
    kept = recorded_limits(scenario.spatial)
    made = {name for name in RESIMULATED_PARAMETERS if name not in LIMIT_PARAMETERS or LIMIT_PARAMETERS[name] in kept}
    recorded_ports = [p for p in ports_for("resim", spatial=scenario.spatial, bend=plant.bend_joints)
                      if not p.crtk or p.full_topic(namespace) in source.topics]
    recorder = PlantRecorder(str(out), scenario, physics_rate, publish_rate, "resim", namespace,
                             plant.shaper.timeout_s, plant.limits, recorded_ports)
    # the sensors and the link, drawn from the recorded seed as the plant drew them
    impairments = Impairments(scenario, plant.time_step_s, every * plant.time_step_s) if scenario.impaired else None
    # the measured outputs the recording has (not the CRTK ones of a plant without them)
    recorded_names = {p.name for p in recorded_ports}
    if impairments is not None:
        impairments.set_wanted([p.name in recorded_names for p in impairments.ports])
    encoder = OutputEncoder(scenario.instrument.n_nodes, scenario.spatial, plant.bend_joints)

    def publish(published: bool) -> None:
        if published:
            output = plant.output()
            recorder.outputs(output)
            if impairments is not None:
                impairments.capture(output)
        if impairments is not None:
            for port_, values, stamp_s in impairments.outputs_due(plant.time_s):
                recorder.write(port_, encoder.encode_values(port_, values, stamp_s), plant.time_s)

    def apply(port_: Port, data: bytes) -> int:
        try:
            if port_.direction is Direction.STATE_COMMAND:
                apply_state_command(plant, state_command(data))
                return 0
            return apply_command(plant, port_, data)
        except CommandRefused:
            return 0  # refused then, refused now: the same reading and the same shaper

    applied = 0
    try:
        publish(True)
        next_command = next_change = 0
        while nanoseconds(plant.time_s) < end_ns:
            now = nanoseconds(plant.time_s)
            while next_change < len(changes) and changes[next_change][0] <= now:
                _, data, changed = changes[next_change]
                recorder.write(PARAMETER_EVENTS, data, plant.time_s)
                for name, value in changed:
                    if name == "publish_rate":
                        every = steps_per_output(plant.time_step_s, value)
                        if impairments is not None:
                            impairments.set_publish_period(every * plant.time_step_s)
                    elif name in LINK_PARAMETERS:
                        if impairments is not None:
                            impairments.set_link(name, value)
                    elif name in made:
                        set_physics_parameter(plant, name, value)
                next_change += 1
            while next_command < len(commands) and commands[next_command][0] <= now:
                _, port, data = commands[next_command]
                recorder.write(port, data, plant.time_s)
                if impairments is None:
                    applied += apply(port, data)
                else:
                    impairments.send(plant.time_s, port, data)
                next_command += 1
            if impairments is not None:
                for port, data in impairments.commands_due(plant.time_s):
                    applied += apply(port, data)
            if not plant.step():
                raise RecordingError(f"the re-simulation failed at t = {plant.time_s:.6f} s: {plant.fault}")
            publish(plant.steps % every == 0)
            if plant.steps % every == 0 and progress is not None:
                progress(plant.time_s)
    finally:
        recorder.close()
    return applied
