"""`flex-instrument-sim bench --soak MINUTES`: the plant in realtime at 1 kHz, publishing at
1 kHz and recording, beside the realtime bench's controller process (bench.haptic_load),
for MINUTES of wall time. Each minute: the resident memory of the plant process and of its
recording writer (VmRSS in /proc/PID/status), and the plant's step time over its last second
(diagnostics step_time_mean_us), one line per sample; at the end the least-squares slope of each
per hour (target: memory < 5 MB/h, no trend in the step time)."""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from ..ros.graph import RosClient, SubprocessPlant, fresh_domain_id
from .bench import diagnostic_values, haptic_load


def rss_mb(pid: int) -> float:
    """A process's resident memory (VmRSS), MB (2^20 bytes)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise ValueError(f"/proc/{pid}/status has no VmRSS: not a running process")


def children(pid: int) -> list[int]:
    """The processes whose parent is pid."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue  # ended meanwhile
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


@dataclass(frozen=True)
class Sample:
    elapsed_s: float
    rss_mb: float
    writer_rss_mb: float
    step_time_us: float
    steps: int
    deadline_misses: int
    recording_drops: int

    def line(self, previous: "Sample") -> str:
        steps = self.steps - previous.steps
        misses = self.deadline_misses - previous.deadline_misses
        return (f"soak minute={self.elapsed_s / 60.0:.2f} rss_mb={self.rss_mb:.1f} "
                f"writer_rss_mb={self.writer_rss_mb:.1f} step_time_mean_us={self.step_time_us:.1f} "
                f"deadline_misses={misses} ({100.0 * misses / max(steps, 1):.3f} %) "
                f"recording_drops={self.recording_drops}")


def _slope_per_hour(samples: list[Sample], value: str) -> float:
    hours = np.array([s.elapsed_s / 3600.0 for s in samples])
    return float(np.polyfit(hours, np.array([getattr(s, value) for s in samples]), 1)[0])


def soak(minutes: float, sample_s: float = 60.0) -> int:
    """Run the soak (see module doc), a sample every sample_s of wall time."""
    count = max(2, round(minutes * 60.0 / sample_s))
    domain = fresh_domain_id()
    with tempfile.TemporaryDirectory() as folder:
        plant = SubprocessPlant({"time_mode": "realtime", "physics_rate": 1000.0, "publish_rate": 1000.0,
                                 "record_path": str(Path(folder) / "soak.mcap")}, domain)
        client = RosClient(domain)
        try:
            diagnostics = client.subscribe("diagnostics", DiagnosticArray, timeout_s=60.0)
            writers = children(plant.process.pid)
            with haptic_load(client):
                samples = [_sample(plant.process.pid, writers, diagnostics, 0.0)]
                started = time.monotonic()
                for k in range(1, count + 1):
                    time.sleep(max(0.0, started + k * sample_s - time.monotonic()))
                    samples.append(_sample(plant.process.pid, writers, diagnostics, time.monotonic() - started))
                    print(samples[-1].line(samples[-2]), flush=True)
        finally:
            client.close()
            plant.stop()
    measured = samples[1:]  # from the end of the first period: the start (imports, buffers filling) is no trend
    print(f"soak minutes={measured[-1].elapsed_s / 60.0:.2f} samples={len(measured)} "
          f"rss_growth_mb_per_h={_slope_per_hour(measured, 'rss_mb'):.2f} "
          f"writer_rss_growth_mb_per_h={_slope_per_hour(measured, 'writer_rss_mb'):.2f} "
          f"step_time_trend_us_per_h={_slope_per_hour(measured, 'step_time_us'):.2f}", flush=True)
    return 0


def _sample(pid: int, writers: list[int], diagnostics, elapsed_s: float) -> Sample:
    values = diagnostic_values(diagnostics.wait_for(after=len(diagnostics), timeout_s=5.0))
    return Sample(elapsed_s, rss_mb(pid), sum(rss_mb(w) for w in writers), float(values["step_time_mean_us"]),
                  int(values["steps"]), int(values["deadline_misses"]), int(values["recording_drops"]))
