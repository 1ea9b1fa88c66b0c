"""`flex-instrument-sim report`: a recording turned into one CSV per topic it can decode, the
plant's figures and summary.json (load -> streams -> figures). Works on recordings of any config
(the tube and the node count come from the recording) and on recordings of other graphs (CSV only)."""

from __future__ import annotations

import json
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import matplotlib
import numpy as np

from ..bag.parameter_events import recorded_parameter_changes
from ..bag.reader import Recording, RecordingError
from ..interface.table import port
from .metrics import peak
from .report_figures import figures, node_force_magnitudes, roll, travel
from .streams import PlantStreams, Stream, load


@dataclass(frozen=True)
class Report:
    """What a report did: its summary (summary.json's content), a line per topic saying what was
    written or why it was skipped (and one per figure not drawn), and, when there are no figures,
    why (None when there are)."""

    summary: dict
    lines: tuple[str, ...]
    problem: Optional[str]

    @property
    def wrote_anything(self) -> bool:
        return bool(self.summary["csv"])


def _save_csv(path: Path, header: str, table: np.ndarray) -> None:
    np.savetxt(path, table, fmt="%.10g", delimiter=",", header=header, comments="")


class _CsvWriters:
    """CSV files written by worker processes while the figures are drawn, because formatting
    millions of numbers is the slowest part of a report. close() waits and re-raises their errors."""

    def __init__(self) -> None:
        self._pool = ProcessPoolExecutor(max_workers=max(1, os.cpu_count() or 1),
                                         mp_context=multiprocessing.get_context("fork"))
        self._jobs: list[Future] = []

    def write(self, path: Path, stream: Stream) -> None:
        """time_s and the columns, 10 significant digits."""
        table = np.column_stack([stream.time_s, stream.table()])
        self._jobs.append(self._pool.submit(_save_csv, path, ",".join(["time_s", *stream.columns]), table))

    def close(self) -> None:
        try:
            for job in self._jobs:
                job.result()
        finally:
            self._pool.shutdown()


def csv_name(topic: str) -> str:
    """The CSV file of a topic: /contact/forces -> contact__forces.csv."""
    return (topic.strip("/").replace("/", "__") or "root") + ".csv"


def _numbers(plant: PlantStreams) -> dict:
    """The summary's numbers (m, N) from the streams that are there."""
    numbers: dict = {}
    if plant.joint_states is not None and plant.tip_pose is not None:
        moved = travel(plant)
        numbers["insertion_range_m"] = [float(np.min(moved.x_in_m)), float(np.max(moved.x_in_m))]
        numbers["tip_travel_range_m"] = [float(np.min(moved.x_out_m)), float(np.max(moved.x_out_m))]
        if plant.spatial:
            turned = roll(plant)
            numbers["rotation_range_deg"] = np.degrees([np.min(turned.roll_in_rad), np.max(turned.roll_in_rad)]).tolist()
            numbers["tip_roll_range_deg"] = np.degrees([np.min(turned.roll_out_rad), np.max(turned.roll_out_rad)]).tolist()
    if plant.proximal_wrench is not None and plant.tube_wrench is not None:
        numbers["peak_drive_force_n"] = peak(plant.proximal_wrench.values[:, 0])
        wall = plant.tube_wrench.values
        numbers["peak_wall_force_n"] = peak(np.hypot(np.hypot(wall[:, 0], wall[:, 1]), wall[:, 2]))
    if plant.contact_forces is not None:
        numbers["peak_node_force_n"] = peak(node_force_magnitudes(plant))
    return numbers


def _parameter_changes(recording: Recording) -> dict:
    """The recorded runtime parameter changes as the summary's parameter_changes (time_s, name,
    value), if there are any that decode."""
    try:
        changes = recorded_parameter_changes(recording)
    except RecordingError:
        return {}
    if not changes:
        return {}
    return {"parameter_changes": [{"time_s": time_ns * 1e-9, "name": name, "value": value}
                                  for time_ns, _, changed in changes for name, value in changed]}


def _topics(names: Sequence[str]) -> str:
    return ", ".join(port(name).topic for name in names)


def _line(topic: str, type_name: str, outcome: str) -> str:
    return f"{topic} {type_name}: {outcome}" if type_name else f"{topic}: {outcome}"


def report(recording: Recording, out: Path, shape_times_s: Optional[Sequence[float]] = None,
           animation_frames: Optional[int] = None) -> Report:
    """Write one CSV per decodable topic, the figures (with animation_frames, insertion.gif of
    that many frames too) and summary.json to out (nothing, not even the folder, when no topic
    can be decoded)."""
    streams = load(recording)
    plant = streams.plant
    chosen = figures(shape_times_s, animation_frames)
    drawable = [figure for figure in chosen if figure.drawable(plant)]
    summary: dict = {"recording": str(recording.path), "duration_s": (recording.end_ns - recording.start_ns) * 1e-9,
                     "messages": recording.counts, "csv": sorted(csv_name(topic) for topic in streams.decoded)}
    if streams.decoded:
        out.mkdir(parents=True, exist_ok=True)
        writers = _CsvWriters()
        try:
            for stream in sorted(streams.decoded.values(), key=lambda s: -s.values.size):  # the longest first
                writers.write(out / csv_name(stream.topic), stream)
            # A fixed legend corner: matplotlib's "best" tests every plotted point against each
            # candidate place, 2 of 12 s on 100 s of 1 kHz data.
            with matplotlib.rc_context({"legend.loc": "upper right"}):
                for figure in drawable:
                    figure.draw(plant, out / figure.file)
        finally:
            writers.close()
        summary.update(_numbers(plant))
        summary.update(_parameter_changes(recording))
    summary["figures"] = [figure.file for figure in drawable]
    summary["skipped"] = streams.skipped
    lines = []
    for topic, type_name in recording.topics.items():
        if topic in streams.decoded:
            note = streams.notes.get(topic)
            outcome = f"wrote {csv_name(topic)} ({len(streams.decoded[topic].time_s)} messages{'; ' + note if note else ''})"
        else:
            outcome = f"skipped, {streams.skipped[topic]}"
        lines.append(_line(topic, type_name, outcome))
    if drawable:
        lines += [f"{figure.file}: not drawn, needs {_topics(figure.needs)}" for figure in chosen
                  if figure not in drawable and figure.applies(plant)]
    if streams.decoded:
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return Report(summary, tuple(lines), _problem(recording, streams.decoded, streams.skipped, bool(drawable)))


def _problem(recording: Recording, decoded: dict, skipped: dict[str, str], drew: bool) -> Optional[str]:
    """Why there are no figures (and, if nothing was decoded, no files at all), or None."""
    if drew:
        return None
    needed = dict.fromkeys(name for figure in figures() for name in figure.needs)
    needs = f"the figures need the plant's topics {_topics(needed)} (under any namespace)"
    if decoded:
        return f"{recording.path}: no figures: {needs} and none was found; wrote CSV files for the other topics"
    if not skipped:
        return f"{recording.path}: nothing written: the recording has no topics"
    reasons = "; ".join(f"{topic}: {reason}" for topic, reason in list(skipped.items())[:3])
    more = f"; and {len(skipped) - 3} more" if len(skipped) > 3 else ""
    return f"{recording.path}: nothing written: no topic could be decoded ({reasons}{more}) and {needs}"
