"""`flex-instrument-sim report`: a recording of the plant turned into figures, one CSV per topic and
summary.json. Works on recordings of any config: the tube and the node count come from the
recording itself (its metadata record, else its tube/markers)."""

from __future__ import annotations

import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from ..core.config import ConfigError, scenario_from_dict  # noqa: E402
from ..physics import Tube  # noqa: E402
from ..bag.reader import Recording, RecordingError, tail_doubles  # noqa: E402
from ..ros.messages import JOINT_STATE_OFFSETS  # noqa: E402
from ..bag.schema import SchemaError, message_class  # noqa: E402
from .metrics import peak  # noqa: E402

#: Numbers at the end of each plant message: name -> (relative topic, column names).
TAIL_COLUMNS = {
    "tip_pose": ("tip/pose", ["x_m", "y_m", "z_m", "qx", "qy", "qz", "qw"]),
    "tip_twist": ("tip/twist", ["vx_m_s", "vy_m_s", "vz_m_s", "wx_rad_s", "wy_rad_s", "wz_rad_s"]),
    "tip_wrench": ("tip/wrench", ["fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm"]),
    "proximal_wrench": ("proximal/wrench", ["fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm"]),
    "tube_wrench": ("tube/wrench", ["fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm"]),
}
CONTACT_COLUMNS = ["x_m", "y_m", "z_m", "fx_n", "fy_n", "fz_n", "fn_n", "ft_n"]


@dataclass
class Stream:
    """One topic's numbers: time (s, log time) and a (samples, columns) table."""

    topic: str
    time_s: np.ndarray
    columns: list[str]
    values: np.ndarray


def _find_topic(recording: Recording, relative: str) -> Optional[str]:
    """The recorded topic that is `relative` in some namespace."""
    for topic in recording.topics:
        if topic == relative or topic.endswith("/" + relative.lstrip("/")):
            return topic
    return None


def _flatten(message, prefix: str = "") -> list[tuple[str, float]]:
    """Numeric fields of a message, depth first, arrays expanded (name[i])."""
    items: list[tuple[str, float]] = []
    for field in message.get_fields_and_field_types():
        value = getattr(message, field)
        name = f"{prefix}{field}"
        if isinstance(value, (bool, int, float)):
            items.append((name, float(value)))
        elif hasattr(value, "get_fields_and_field_types"):
            items += _flatten(value, name + ".")
        elif hasattr(value, "__len__") and not isinstance(value, (str, bytes)):
            for i, element in enumerate(value):
                if isinstance(element, (bool, int, float)):
                    items.append((f"{name}[{i}]", float(element)))
                elif hasattr(element, "get_fields_and_field_types"):
                    items += _flatten(element, f"{name}[{i}].")
    return items


_CDR_PRIMITIVES = {"double": "<f8", "float": "<f4", "int64": "<i8", "uint64": "<u8", "int32": "<i4", "uint32": "<u4",
                   "int16": "<i2", "uint16": "<u2", "int8": "i1", "uint8": "u1", "octet": "u1", "boolean": "u1"}


def _fixed_layout(message, prefix: str = "") -> Optional[list[tuple[str, str]]]:
    """(name, numpy type) of every field of a message made only of numeric primitives and
    nested messages of them (a fixed CDR layout), or None."""
    fields = []
    for field, kind in message.get_fields_and_field_types().items():
        value = getattr(message, field)
        if kind in _CDR_PRIMITIVES:
            fields.append((prefix + field, _CDR_PRIMITIVES[kind]))
        elif hasattr(value, "get_fields_and_field_types"):
            nested = _fixed_layout(value, f"{prefix}{field}.")
            if nested is None:
                return None
            fields += nested
        else:
            return None
    return fields


def _fixed_stream(topic: str, times: np.ndarray, payloads: list[bytes], kind) -> Optional[Stream]:
    """Decode a fixed-layout topic with numpy (CDR: little-endian, each field aligned to its size
    after the 4-byte encapsulation header), checked against the reference decoder."""
    first = deserialize_message(payloads[0], kind)
    layout = _fixed_layout(first)
    if not layout or len({len(p) for p in payloads}) != 1 or payloads[0][1] != 1:  # 1: little-endian CDR
        return None
    offsets, position = [], 0
    for _, dtype in layout:
        size = np.dtype(dtype).itemsize
        position = -(-position // size) * size
        offsets.append(4 + position)
        position += size
    block = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), -1)
    if 4 + position > block.shape[1]:
        return None
    values = np.column_stack([block[:, o:o + np.dtype(t).itemsize].copy().view(t)[:, 0].astype(float)
                              for o, (_, t) in zip(offsets, layout)])
    for index in (0, len(payloads) - 1):
        reference = [v for _, v in _flatten(deserialize_message(payloads[index], kind))]
        if reference != values[index].tolist():
            return None
    return Stream(topic, times, [name for name, _ in layout], values)


def generic_stream(recording: Recording, topic: str) -> Optional[Stream]:
    """Any topic of an installed type, flattened to its numeric fields: decoded with numpy when
    its layout is fixed, else deserialized message by message (the first message fixes the
    columns; later messages with other shapes are skipped)."""
    try:
        kind = message_class(recording.topics[topic])
    except SchemaError:
        return None
    times, payloads = recording.payloads(topic)
    if not payloads:
        return None
    fixed = _fixed_stream(topic, times, payloads, kind)
    if fixed is not None:
        return fixed
    rows, kept, columns = [], [], None
    for time_s, data in zip(times, payloads):
        items = _flatten(deserialize_message(data, kind))
        names = [n for n, _ in items]
        if columns is None:
            columns = names
        if names == columns:
            rows.append([v for _, v in items])
            kept.append(time_s)
    if not columns:
        return None
    return Stream(topic, np.asarray(kept), columns, np.asarray(rows, dtype=float).reshape(len(rows), len(columns)))


def _verified_tail(recording: Recording, topic: str, columns: list[str]) -> Optional[Stream]:
    """The fast path for a fixed-layout plant message, checked against the reference decoder on
    its first and last message; None if the layout is not what it assumes."""
    times, payloads = recording.payloads(topic)
    if not payloads:
        return None
    try:
        values = tail_doubles(payloads, len(columns))
    except RecordingError:
        return None
    kind = message_class(recording.topics[topic])
    for index in (0, len(payloads) - 1):
        reference = [v for _, v in _flatten(deserialize_message(payloads[index], kind))][-len(columns):]
        if not np.array_equal(np.asarray(reference), values[index]):
            return None
    return Stream(topic, times, columns, values)


def _joint_states(recording: Recording, topic: str) -> Stream:
    times, payloads = recording.payloads(topic)
    kind = message_class(recording.topics[topic])
    # Fixed layout for the plant's single joint (the one its direct serializer writes).
    if payloads and len({len(p) for p in payloads}) == 1:
        block = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), -1)
        length = block.shape[1]
        values = np.stack([block[:, length - offset: length - offset + 8].copy().view("<f8")[:, 0]
                           for offset in JOINT_STATE_OFFSETS], axis=1)
        first, last = (deserialize_message(payloads[i], kind) for i in (0, -1))
        if all(np.array_equal([m.position[0], m.velocity[0], m.effort[0]], values[i]) for m, i in ((first, 0), (last, -1))):
            return Stream(topic, times, ["position_m", "velocity_m_s", "effort_n"], values)
    rows = [(m.position[0], m.velocity[0], m.effort[0]) for m in (deserialize_message(p, kind) for p in payloads)]
    return Stream(topic, times, ["position_m", "velocity_m_s", "effort_n"], np.asarray(rows).reshape(-1, 3))


def _per_node(recording: Recording, topic: str, width: int) -> Optional[np.ndarray]:
    """(samples, nodes, width) from a Float64MultiArray or PoseArray of the plant."""
    times, payloads = recording.payloads(topic)
    if not payloads:
        return None
    kind = message_class(recording.topics[topic])
    first = deserialize_message(payloads[0], kind)
    n_nodes = len(first.data) // width if hasattr(first, "data") else len(first.poses)
    try:
        values = tail_doubles(payloads, n_nodes * width)
    except RecordingError:
        return None
    return values.reshape(len(payloads), n_nodes, width)


def _tube_from(recording: Recording) -> Optional[Tube]:
    data = recording.scenario_data()
    if data is None:
        return None
    try:
        return scenario_from_dict(data, str(recording.path)).tube
    except ConfigError:
        return None


def _save_csv(path: Path, header: str, table: np.ndarray) -> None:
    np.savetxt(path, table, fmt="%.10g", delimiter=",", header=header, comments="")


class _CsvWriters:
    """CSV files written by worker processes while the figures are drawn: formatting a million
    numbers is the slowest part of a report. close() waits for them and re-raises their errors."""

    def __init__(self):
        context = multiprocessing.get_context("fork")
        self._pool = ProcessPoolExecutor(max_workers=max(1, os.cpu_count() or 1), mp_context=context)
        self._jobs = []

    def write(self, path: Path, stream: Stream) -> None:
        """time_s and the columns, 10 significant digits."""
        table = np.column_stack([stream.time_s, stream.values])
        self._jobs.append(self._pool.submit(_save_csv, path, ",".join(["time_s", *stream.columns]), table))

    def close(self) -> None:
        try:
            for job in self._jobs:
                job.result()
        finally:
            self._pool.shutdown()


def _figure(path: Path, title: str, xlabel: str, ylabel: str, curves, aspect: Optional[str] = None) -> None:
    fig, ax = plt.subplots(figsize=(7, 4) if aspect is None else (5, 5))
    for x, y, label, style in curves:
        ax.plot(x, y, style, lw=0.8, label=label)
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
    if aspect:
        ax.set_aspect(aspect)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _safe_name(topic: str) -> str:
    return topic.strip("/").replace("/", "__") or "root"


def report(recording: Recording, out: Path, shape_times_s: Optional[Sequence[float]] = None) -> dict:
    """Write the figures, one CSV per topic and summary.json to out; returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    streams: dict[str, Stream] = {}
    for name, (relative, columns) in TAIL_COLUMNS.items():
        topic = _find_topic(recording, relative)
        stream = _verified_tail(recording, topic, columns) if topic else None
        if stream is not None:
            streams[name] = stream
    joint_topic = _find_topic(recording, "joint_states")
    if joint_topic:
        streams["joint_states"] = _joint_states(recording, joint_topic)
    contact_topic = _find_topic(recording, "contact/forces")
    contact = _per_node(recording, contact_topic, 8) if contact_topic else None
    nodes_topic = _find_topic(recording, "instrument/nodes")
    nodes = _per_node(recording, nodes_topic, 7) if nodes_topic else None
    handled = {s.topic for s in streams.values()} | {t for t in (contact_topic, nodes_topic) if t}

    written_csv = []
    csv_writers = _CsvWriters()
    for stream in streams.values():
        path = out / f"{_safe_name(stream.topic)}.csv"
        csv_writers.write(path, stream)
        written_csv.append(path.name)
    if contact is not None:
        times, _ = recording.payloads(contact_topic)
        columns = [f"node{n}_{c}" for n in range(contact.shape[1]) for c in CONTACT_COLUMNS]
        csv_writers.write(out / f"{_safe_name(contact_topic)}.csv", Stream(contact_topic, times, columns, contact.reshape(len(times), -1)))
        written_csv.append(f"{_safe_name(contact_topic)}.csv")
    if nodes is not None:
        times, _ = recording.payloads(nodes_topic)
        columns = [f"node{n}_{c}" for n in range(nodes.shape[1]) for c in ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")]
        csv_writers.write(out / f"{_safe_name(nodes_topic)}.csv", Stream(nodes_topic, times, columns, nodes.reshape(len(times), -1)))
        written_csv.append(f"{_safe_name(nodes_topic)}.csv")
    for topic in recording.topics:
        if topic in handled or not recording.counts.get(topic):
            continue
        stream = generic_stream(recording, topic)
        if stream is not None:
            csv_writers.write(out / f"{_safe_name(topic)}.csv", stream)
            written_csv.append(f"{_safe_name(topic)}.csv")

    summary: dict = {"recording": str(recording.path), "duration_s": (recording.end_ns - recording.start_ns) * 1e-9,
                     "messages": recording.counts, "csv": sorted(written_csv)}
    figures = []
    tube = _tube_from(recording)
    joints, tip = streams.get("joint_states"), streams.get("tip_pose")
    if joints is not None and tip is not None:
        t, x_in = joints.time_s, joints.values[:, 0]
        tip_xy = np.interp(t, tip.time_s, tip.values[:, 0]), np.interp(t, tip.time_s, tip.values[:, 1])
        if tube is not None:
            x_out = tube.arc_lengths(np.column_stack(tip_xy))
            x_out -= x_out[0] - x_in[0]
            out_label = "tip travel along the tube (from the input's start)"
        else:
            x_out = tip_xy[0] - tip_xy[0][0] + x_in[0]
            out_label = "tip x (from the input's start)"
        _figure(out / "motion.png", "input and tip motion", "time, s", "m",
                [(t, x_in, "insertion (input)", "-"), (t, x_out, out_label, "-")])
        _figure(out / "hysteresis.png", "tip against input (hysteresis)", "x in, m", "x out, m",
                [(x_in, x_out, "x out", "-"), (x_in, x_in, "x out = x in", "k:")], aspect="equal")
        v_out = np.gradient(x_out, t) if len(t) > 1 else np.zeros_like(t)
        _figure(out / "velocities.png", "input and tip velocity (stick-slip)", "time, s", "m/s",
                [(t, joints.values[:, 1], "v in", "-"), (t, v_out, "v out", "-")])
        figures += ["motion.png", "hysteresis.png", "velocities.png"]
        summary["insertion_range_m"] = [float(np.min(x_in)), float(np.max(x_in))]
        summary["tip_travel_range_m"] = [float(np.min(x_out)), float(np.max(x_out))]
    proximal, wall = streams.get("proximal_wrench"), streams.get("tube_wrench")
    if proximal is not None and wall is not None:
        _figure(out / "forces.png", "proximal (drive) and wall force", "time, s", "N",
                [(proximal.time_s, proximal.values[:, 0], "proximal Fx (drive)", "-"),
                 (wall.time_s, wall.values[:, 0], "wall Fx", "-"), (wall.time_s, wall.values[:, 1], "wall Fy", "-")])
        figures.append("forces.png")
        summary["peak_drive_force_n"] = peak(proximal.values[:, 0])
        summary["peak_wall_force_n"] = peak(np.hypot(wall.values[:, 0], wall.values[:, 1]))
    if contact is not None:
        times, _ = recording.payloads(contact_topic)
        magnitude = np.hypot(contact[:, :, 3], contact[:, :, 4])
        fig, ax = plt.subplots(figsize=(7, 4))
        for k in range(magnitude.shape[1]):
            ax.plot(times, magnitude[:, -1 - k], lw=0.7, label=f"node {2 * k + 1}" if k < 6 else None)
        ax.set(title="contact force at every node (paper numbering: 1 = tip)", xlabel="time, s", ylabel="N")
        ax.legend(fontsize=7)
        fig.savefig(out / "node_forces.png", dpi=120, bbox_inches="tight")
        plt.close(fig)
        figures.append("node_forces.png")
        summary["peak_node_force_n"] = float(np.max(magnitude)) if magnitude.size else 0.0
    if nodes is not None:
        times, _ = recording.payloads(nodes_topic)
        chosen = shape_times_s if shape_times_s else np.linspace(times[0], times[-1], 5)
        fig, ax = plt.subplots(figsize=(6, 6))
        if tube is not None:
            centre = tube.centre_line()
            ax.plot(centre[:, 0], centre[:, 1], "k-.", lw=0.6, label="centre line")
            for offset in (tube.inner_offset_m, tube.outer_offset_m):
                for wall_line in tube.walls(offset):
                    ax.plot(wall_line[:, 0], wall_line[:, 1], color="0.7", lw=0.5)
        for when in chosen:
            index = int(np.argmin(np.abs(times - when)))
            ax.plot(nodes[index, :, 0], nodes[index, :, 1], "o-", ms=2, lw=0.8, label=f"t = {times[index]:.2f} s")
        ax.set(title="instrument in the tube", xlabel="x, m", ylabel="y, m", aspect="equal")
        ax.legend(fontsize=7)
        fig.savefig(out / "shape.png", dpi=120, bbox_inches="tight")
        plt.close(fig)
        figures.append("shape.png")
    csv_writers.close()
    summary["figures"] = figures
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
