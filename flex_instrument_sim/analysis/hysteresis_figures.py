"""The figures of `fit-hysteresis` (PNG, matplotlib's Agg backend): the fit against the measured
record, and the held-out tracking without and with compensation. Lengths are drawn in mm."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .hysteresis_fit import Fit, Record  # noqa: E402
from .hysteresis_tracking import Drive, Motion, Tracking  # noqa: E402

MM = 1e3


def fit_figure(record: Record, fitted: Fit, model_name: str, path: Path) -> None:
    """x_out against x_in (the loops) and both over time, measured and fitted; the part before the
    input's first reversal, not counted in the fit, dotted."""
    x0, y0 = record.x_in_m[0], record.x_out_m[0]
    x_in, x_out, model = (record.x_in_m - x0) * MM, (record.x_out_m - y0) * MM, (fitted.response_m - y0) * MM
    before, counted = slice(0, record.counted_from + 1), record.counted
    fig, (loops, times) = plt.subplots(1, 2, figsize=(12, 4.8))
    loops.plot(x_in[before], x_out[before], ":", color="0.5", lw=0.8, label="measured, before the first reversal")
    loops.plot(x_in[counted], x_out[counted], "-", color="tab:blue", lw=0.9, label="measured")
    loops.plot(x_in[counted], model[counted], "-", color="tab:orange", lw=0.9, label=f"{model_name} fit")
    loops.set(title=f"tip travel against input (fit RMS {fitted.rms_m * MM:.3f} mm)",
              xlabel=f"x_in - {x0:.4f} m, mm", ylabel=f"x_out - {y0:.4f} m, mm")
    loops.legend(fontsize=8)
    times.plot(record.time_s, x_in, "k:", lw=0.8, label="x_in")
    times.plot(record.time_s, x_out, "-", color="tab:blue", lw=0.9, label="x_out measured")
    times.plot(record.time_s, model, "-", color="tab:orange", lw=0.9, label="x_out fitted")
    times.axvline(record.time_s[record.counted_from], color="0.6", lw=0.6, ls="--", label="first reversal")
    times.set(title="over time", xlabel="time, s", ylabel="mm")
    times.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def tracking_figure(runs: Sequence[tuple[Motion, Drive, Tracking, Tracking]], model_name: str, path: Path) -> None:
    """Per held-out motion and drive (one row): desired and measured tip displacement without and
    with the compensator, the compensated command and where the drive went, and the errors."""
    fig, axes = plt.subplots(len(runs), 2, figsize=(12, 3.4 * len(runs)), squeeze=False)
    for (motion, drive, without, compensated), (travel, error) in zip(runs, axes):
        origin = compensated.command_m[0]
        travel.plot(without.time_s, without.desired_m * MM, "k-", lw=1.2, label="desired")
        travel.plot(without.time_s, without.travel_m * MM, "-", color="tab:red", lw=0.9,
                    label=f"without compensation (RMS {without.rms_m * MM:.3f} mm)")
        travel.plot(compensated.time_s, compensated.travel_m * MM, "-", color="tab:green", lw=0.9,
                    label=f"with {model_name} (RMS {compensated.rms_m * MM:.3f} mm)")
        travel.plot(compensated.time_s, (compensated.command_m - origin) * MM, ":", color="tab:green", lw=0.8,
                    label="compensated command")
        if drive is Drive.COMMANDED:
            travel.plot(compensated.time_s, (compensated.drive_m - origin) * MM, "--", color="tab:olive", lw=0.7,
                        label="where the drive went")
        travel.set(title=f"held out: {motion.name.replace('_', '-')}, {drive.value} drive", xlabel="time, s",
                   ylabel="displacement, mm")
        travel.legend(fontsize=7)
        error.plot(without.time_s, without.error_m * MM, "-", color="tab:red", lw=0.9, label="without")
        error.plot(compensated.time_s, compensated.error_m * MM, "-", color="tab:green", lw=0.9, label="with")
        error.axhline(0.0, color="k", lw=0.5)
        error.set(title="tracking error (tip minus desired)", xlabel="time, s", ylabel="mm")
        error.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
