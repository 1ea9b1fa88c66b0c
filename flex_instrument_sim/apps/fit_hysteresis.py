"""`flex-instrument-sim fit-hysteresis`: fit a compensation model to a SOURCE, test its inverse on
held-out motions of the plant, and write hysteresis.json (what `compensation.load` reads), fit.png
and held_out.png."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Optional

from ..analysis.hysteresis_figures import fit_figure, tracking_figure
from ..analysis.hysteresis_fit import fit
from ..analysis.hysteresis_source import measure
from ..analysis.hysteresis_tracking import APPROACH_S, Drive, approach, held_out_motions, run_transient, track
from ..compensation import PrandtlIshlinskii, parameters_dict

#: What each drive of the held-out runs is, as hysteresis.json says it.
DRIVES = {
    Drive.COMMANDED.value: "the commands as the plant follows a controller's insertion/position_cmd stream "
                           "(its command shaper, within the scenario's drive limits)",
    Drive.DIRECT.value: "the drive straight to each command at up to the scenario's max_speed_m_s, no acceleration "
                        "limit, no stream following: as near the compensator alone as the physics allows",
}


def run(source: str, model_name: str, out: Path, overrides: Optional[dict] = None, plant: Optional[str] = None,
        say: Callable[[str], None] = print) -> dict:
    """Fit, test on the held-out motions, write the outputs to out; returns hysteresis.json's content."""
    say(f"reading {source}")
    measured = measure(source, overrides, plant)
    record = measured.record
    fitted = fit(model_name, record)
    say(f"fitted {model_name} on {measured.data} of {measured.source}: RMS {fitted.rms_m * 1e3:.3f} mm")
    transient = measured.transient if measured.transient is not None else run_transient(measured.plant)
    start = approach(transient, measured.plant, record.amplitude_m)
    reference = float(record.x_in_m[0])
    held_out, runs = {}, []
    for motion in held_out_motions(record.amplitude_m, measured.frequency_hz):
        held_out[motion.name] = {"motion": motion.describe()}
        for drive in Drive:
            without = track(start, measured.plant, motion, drive)
            compensated = track(start, measured.plant, motion, drive, fitted.model.compensator(reference))
            runs.append((motion, drive, without, compensated))
            held_out[motion.name][drive.value] = {"rms_without_m": without.rms_m, "rms_with_m": compensated.rms_m,
                                                  "improvement": without.rms_m / compensated.rms_m}
            say(f"held out {motion.name}, {drive.value} drive: RMS {without.rms_m * 1e3:.3f} mm without, "
                f"{compensated.rms_m * 1e3:.3f} mm with")
    result = {
        "model": model_name,
        "parameters": parameters_dict(fitted.model),
        "reference_input_m": reference,
        "fit": {
            "source": measured.source,
            "data": measured.data,
            "counted_from_s": float(record.time_s[record.counted_from]),
            "counted": "from the input's first reversal (the friction state before it is not known)",
            "samples": len(record.time_s) - record.counted_from,
            "input_amplitude_m": record.amplitude_m,
            "rms_m": fitted.rms_m,
        },
        "held_out": {
            "plant": measured.plant.name,
            "start": f"after {measured.plant.name}'s phases before its sine (all without one), then back "
                     f"{record.amplitude_m:.4g} m and forward again in {APPROACH_S:g} s: at rest, pushed in, "
                     f"at {start.insertion_m:.4f} m",
            "error": "tip displacement along the tube minus the desired displacement",
            "drives": DRIVES,
            "motions": held_out,
        },
    }
    if measured.loop is not None:
        result["fit"]["loop_width_m"] = measured.loop.backlash_m
    if isinstance(fitted.model, PrandtlIshlinskii):
        result["inverse"] = parameters_dict(fitted.model.inverse())
    out.mkdir(parents=True, exist_ok=True)
    (out / "hysteresis.json").write_text(json.dumps(result, indent=2) + "\n")
    fit_figure(record, fitted, model_name, out / "fit.png")
    tracking_figure(runs, model_name, out / "held_out.png")
    say(f"wrote hysteresis.json, fit.png and held_out.png to {out}")
    return result


def summary_line(result: dict) -> str:
    """One JSON line: the model, its parameters, the fit's RMS and the held-out RMS without and with
    compensation per motion and drive (m)."""
    held_out = {name: {drive: {"without_m": entry[drive]["rms_without_m"], "with_m": entry[drive]["rms_with_m"]}
                       for drive in DRIVES}
                for name, entry in result["held_out"]["motions"].items()}
    return json.dumps({"model": result["model"], "parameters": result["parameters"],
                       "fit_rms_m": result["fit"]["rms_m"], "held_out_rms": held_out})
