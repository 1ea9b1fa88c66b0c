"""`flex-instrument-sim demo`: the plant and the scenario driver together, as a user runs them, on
the packaged default (the paper's insertion into the 90 deg arc): the plant records the run, and
the recording is turned into the report's figures."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from ..ros.graph import SubprocessPlant, cli_command, isolate_ros_traffic, isolated_domain_id


def run(out: Path, time_mode: str = "lockstep", profile: tuple[str, ...] = ("insertion",)) -> int:
    out.mkdir(parents=True, exist_ok=True)
    recording = out / "run.mcap"
    recording.unlink(missing_ok=True)
    domain = isolated_domain_id()
    print(f"plant ({time_mode} mode, recording to {recording}) and driver ({' '.join(profile)}) in ROS domain {domain}",
          flush=True)
    plant = SubprocessPlant({"time_mode": time_mode, "record_path": str(recording)}, domain)
    env = {**os.environ, **isolate_ros_traffic(domain)}
    try:
        driver = subprocess.run(cli_command("drive", *profile), env=env)
    finally:
        code = plant.stop()
    if driver.returncode != 0 or code != 0:
        print(f"flex-instrument-sim demo: driver exited with {driver.returncode}, plant with {code}:\n{plant.output}",
              file=sys.stderr)
        return 1
    from ..analysis.report import report
    from ..bag.reader import open_recording

    summary = report(open_recording(recording), out / "report").summary
    print(json.dumps({k: v for k, v in summary.items() if k not in ("messages", "csv", "skipped")}, indent=2))
    print(f"recording: {recording}\nfigures: {', '.join(str(out / 'report' / f) for f in summary['figures'])}")
    return 0
