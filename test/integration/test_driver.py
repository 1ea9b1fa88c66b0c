"""The scenario driver from the command line: its rate wherever --rate-hz stands."""

import os
import re
import subprocess

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from flex_instrument_sim.ros.graph import cli_command
from flex_instrument_sim.testing import plant_session


def _accepted(message: DiagnosticArray) -> int:
    return int({kv.key: kv.value for kv in message.status[0].values}["accepted_commands"])


@pytest.mark.parametrize("arguments", [("--rate-hz", "1000", "sine"), ("sine", "--rate-hz", "1000")])
def test_drive_rate_hz_is_taken_before_or_after_the_profile(arguments):
    """A 0.2 s sine at 1000 commands per simulated second, --rate-hz before or after the profile:
    the driver drives at 1000 Hz and the plant takes its commands. How many it sends depends on
    the machine (a Python driver at 1 kHz misses clock ticks: 53 of 200 on a machine at load 3.5,
    2 beside another realtime plant), and a plant held up for more than ten of them loses the
    oldest (the commands' QoS keeps the last 10)."""
    with plant_session({"time_mode": "realtime", "publish_rate": 1000.0, "spin_wait": False}) as session:
        diagnostics = session.client.subscribe("diagnostics", DiagnosticArray)
        driver = subprocess.run(cli_command("drive", *arguments, "--frequency-hz", "5", "--cycles", "1"),
                                env=dict(os.environ), capture_output=True, text=True, timeout=60)
        assert driver.returncode == 0, driver.stderr
        assert "0.20 s of profile at 1000 Hz" in driver.stderr
        sent = int(re.search(r"profile done at t = \S+ s after (\d+) commands", driver.stderr).group(1))
        last = diagnostics.wait_for(lambda m: _accepted(m) > 0, timeout_s=5.0)
    assert 1 <= sent <= 201 and _accepted(last) <= sent
