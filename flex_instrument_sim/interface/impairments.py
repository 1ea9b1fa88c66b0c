"""What a controller really gets (`sensors:` and `link:`), per port of the interface table: the
measured values of each periodic output, when each reaches the controller (or that it is lost),
and when each command acts. The node's loop and resim both go through `Impairments`, so that a
recording re-simulates bit for bit; with both sections absent nobody builds one.

Stamps: an output's stamp is the simulated time of the state its values describe (the publish
period's); it is published at stamp + its sensor latency + the output link's delay. Which
quantity measures which values is `sensor_layouts`.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ..core.config import SENSED_QUANTITIES, Scenario
from ..core.link import CommandLink, LinkChannel, OutputLine, random_stream
from ..core.plant import bend_joints
from ..core.sensors import Part, SensorSuite, VectorLayout
from ..physics import StepOutput
from .table import LINK_PARAMETERS, Direction, Port, ports


def sensor_layouts(spatial: bool, bend_joints: int = 0) -> tuple[dict[str, int], dict[str, VectorLayout]]:
    """(each quantity's components, the measured vector of each sensed port by name). joint_effort
    is the one sensor of joint_states' effort and proximal/wrench's force x (the same draw); the
    wrench sensors' components: proximal's 0-2, tip's 3-5. The joint sensors measure the drive's
    joints; a bending section's (bend_joints of them, after the drive's) are exact: the section is
    where the plant sets it."""
    j = 2 if spatial else 1
    all_ = j + bend_joints
    joints = tuple(range(j))
    widths = {"joint_position": j, "joint_velocity": j, "joint_effort": j, "tip_position": 3, "tip_orientation": 3,
              "wrench_force": 6, "wrench_torque": 6}
    layouts = {
        "joint_states": VectorLayout(3 * all_, (Part("joint_position", joints, joints),
                                                Part("joint_velocity", tuple(range(all_, all_ + j)), joints),
                                                Part("joint_effort", tuple(range(2 * all_, 2 * all_ + j)), joints))),
        "tip_pose": VectorLayout(7, (Part("tip_position", (0, 1, 2), (0, 1, 2)),), orientation_column=3),
        "proximal_wrench": VectorLayout(6, (Part("joint_effort", (0,), (0,)), Part("wrench_force", (1, 2), (1, 2)),
                                            Part("wrench_torque", (3, 4, 5), (0, 1, 2)))),
        "tip_wrench": VectorLayout(6, (Part("wrench_force", (0, 1, 2), (3, 4, 5)),
                                       Part("wrench_torque", (3, 4, 5), (3, 4, 5)))),
    }
    return widths, layouts


def impaired_outputs(spatial: bool, bend: tuple[str, ...] = ()) -> tuple[Port, ...]:
    """The periodic outputs the sensors and the output link act on: every OUTPUT but /clock (the CRTK
    ones too, whether or not the plant has them, so that the draws do not depend on crtk_interface)."""
    return tuple(p for p in ports(Direction.OUTPUT, spatial=spatial, bend=bend) if p.name != "clock")


class Impairments:
    """The sensors and both directions of the link of a scenario's plant (see module doc).

    Outputs: `capture(out)` once a publish period (every draw is made, whichever messages are
    built: `set_wanted`), then `outputs_due(now_s)` at every step. Commands: `send(time_s, port,
    data)` as each arrives, then `commands_due(now_s)` before every step.
    """

    def __init__(self, scenario: Scenario, time_step_s: float, publish_period_s: float):
        self.time_step_s = time_step_s
        bend = bend_joints(scenario)
        self.ports = impaired_outputs(scenario.spatial, bend)
        widths, layouts = sensor_layouts(scenario.spatial, len(bend))
        # one measured vector per sensed output, shared by the ports that carry its values (CRTK's measured_*)
        sources = [p.values_of or p.name for p in self.ports]
        vectors: dict[str, int] = {}
        for source in sources:
            if source in layouts:
                vectors.setdefault(source, len(vectors))
        self.sensors = SensorSuite(scenario.sensors, widths, [layouts[source] for source in vectors], publish_period_s)
        #: Per port: its index among the suite's vectors (None: not measured) and its latency (s).
        self._vector: list[Optional[int]] = [vectors.get(source) for source in sources]
        self.latencies_s = [0.0 if vector is None else self.sensors.latencies_s[vector] for vector in self._vector]
        self._latencies_s = np.array(self.latencies_s)
        #: Per measured vector, the values of the first port that carries them (the suite measures each once a period).
        self._true_values = tuple(self.ports[sources.index(source)].values for source in vectors)
        self._port_vectors = list(zip(self.ports, self._vector))
        sensors = scenario.sensors
        self._sensors_on = [name for name in SENSED_QUANTITIES if getattr(sensors, name).on] + \
            (["wrench"] if sensors.wrench.on else [])
        seed, link = sensors.seed, scenario.link
        self.output_link = LinkChannel(link.outputs, len(self.ports), random_stream(seed, "outputs"))
        self.output_line = OutputLine(len(self.ports), [layout.width for layout in self.sensors.layouts],
                                      link.outputs.reorder)
        self._wanted_list: Optional[list[bool]] = None
        self.set_wanted(None)
        commands = ports(Direction.COMMAND, Direction.STATE_COMMAND, spatial=scenario.spatial, bend=bend)
        self._command_topics = {p.name: i for i, p in enumerate(commands)}
        self.command_link = CommandLink(link.commands, seed, len(commands))

    def set_publish_period(self, period_s: float) -> None:
        self.sensors.set_period(period_s)

    def set_link(self, name: str, value: float) -> None:
        """A runtime link parameter (LINK_PARAMETERS) from the next message on."""
        direction, field = LINK_PARAMETERS[name]
        channel = self.command_link if direction == "commands" else self.output_link
        channel.set(**{field: value})

    def set_wanted(self, wanted: Optional[Sequence[bool]]) -> None:
        """Which ports' messages `capture` builds from now on (None: all), in `ports`' order; the
        draws and every due time are the same whichever."""
        wanted = [True] * len(self.ports) if wanted is None else [bool(w) for w in wanted]
        if wanted == self._wanted_list:
            return  # the loop asks at every publish period
        self._wanted_list = wanted
        self._wanted = np.array(wanted, dtype=bool)
        self._measure = any(want and vector is not None for want, vector in zip(wanted, self._vector))

    def capture(self, out: StepOutput) -> None:
        """One publish period's outputs at out.time_s: put in flight unless lost or not wanted, and
        measured (the values of the other ports are made when they are due)."""
        self.sensors.advance()
        link = self.output_link
        row = link.advance()
        line = self.output_line
        slot = line.put(out.time_s, self._latencies_s, link.block_delays_s, link.block_lost, row, self._wanted, out)
        if self._measure:
            self.sensors.measure_into(tuple([values(out) for values in self._true_values]), line.rows[slot])

    def outputs_due(self, now_s: float) -> list[tuple[Port, np.ndarray, float]]:
        """The outputs that reach the controller at the step that ends at now_s: (port, values,
        stamp s), in order. Measured values are views, good until the next capture."""
        line = self.output_line
        if line.next_due_s > now_s + 1e-3 * self.time_step_s:
            return []
        items, parts, port_vectors = line.items, line.parts, self._port_vectors
        due = []
        append = due.append
        for slot, stream in zip(*line.take(now_s, self.time_step_s)):
            port, vector = port_vectors[stream]
            out = items[slot]
            append((port, port.values(out) if vector is None else parts[slot][vector], out.time_s))
        return due

    def send(self, time_s: float, command: Port, data: bytes) -> Optional[float]:
        """A command on port `command` that arrived at time_s (s): when it acts, or None if the link
        loses it."""
        return self.command_link.send(time_s, (command, data), self._command_topics[command.name])

    def commands_due(self, now_s: float) -> list[tuple[Port, bytes]]:
        """The commands (port, serialized bytes) that act from the step starting at now_s, in order."""
        return self.command_link.arrived(now_s, self.time_step_s)

    def diagnostics(self) -> dict[str, object]:
        """What is on and what was lost (diagnostics keys)."""
        commands, outputs = self.command_link, self.output_link
        return {
            "sensors_on": ", ".join(self._sensors_on),
            "link_command_delay_s": f"{commands.spec.delay_s:g}", "link_command_jitter_s": f"{commands.spec.jitter_s:g}",
            "link_command_loss": f"{commands.spec.loss:g}", "commands_lost": commands.lost,
            "commands_in_flight": len(self.command_link.line),
            "link_output_delay_s": f"{outputs.spec.delay_s:g}", "link_output_jitter_s": f"{outputs.spec.jitter_s:g}",
            "link_output_loss": f"{outputs.spec.loss:g}", "link_outputs_dropped": outputs.lost,
            "outputs_in_flight": len(self.output_line),
            "sensor_latencies_s": ", ".join(f"{p.topic} {lat:g}" for p, lat in zip(self.ports, self.latencies_s) if lat),
        }
