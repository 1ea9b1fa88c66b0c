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
    """A 0.2 s sine at 1000 commands per simulated second: the driver sends up to 201 commands, more
    than twice the 21 of the default 100 Hz (a Python driver at 1 kHz misses clock ticks: 53 of 200
    on a machine at load 3.5), and the plant accepts every one."""
    with plant_session({"time_mode": "realtime", "publish_rate": 1000.0}) as session:
        diagnostics = session.client.subscribe("diagnostics", DiagnosticArray)
        driver = subprocess.run(cli_command("drive", *arguments, "--frequency-hz", "5", "--cycles", "1"),
                                env=dict(os.environ), capture_output=True, text=True, timeout=60)
        assert driver.returncode == 0, driver.stderr
        seen = len(diagnostics)
        last = diagnostics.wait_for(after=seen, timeout_s=5.0)
    sent = int(re.search(r"profile done at t = \S+ s after (\d+) commands", driver.stderr).group(1))
    assert 2 * 21 < sent <= 201 and _accepted(last) == sent
