"""Streamed position commands through ROS give the physics (issue: in the loop, the plant gives
the physics): a steady ramp streamed into the frictionless arc pushes with EI / (2 R^2) and no
ripple from the command rate, and the paper's fine-manipulation sine streamed at 100 Hz gives the
backlash of offline simulation."""

import statistics

import pytest

from flex_instrument_sim.apps.bench import streamed_ramp, streamed_sine
from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.physics import Arc

RIPPLE_LIMIT_N = 0.25e-3


def _pushing_force_n() -> float:
    """EI / (2 R^2) of the packaged arc case: the force that bends the wire into the arc per unit
    of insertion (MODEL.md §8)."""
    scenario = load_scenario("insertion_arc_mu0")
    radius = next(s.radius_m for s in scenario.tube.segments if isinstance(s, Arc))
    return scenario.instrument.section.bending_stiffness_nm2 / (2.0 * radius**2)


@pytest.mark.parametrize("command_rate_hz", [100.0, 1000.0])
def test_a_streamed_ramp_in_lockstep_pushes_with_the_bending_force_without_ripple(command_rate_hz):
    result = streamed_ramp("lockstep", command_rate_hz, seconds=1.0)
    assert result.mean_force_n == pytest.approx(_pushing_force_n(), rel=0.10)
    assert result.ripple_n < RIPPLE_LIMIT_N


@pytest.mark.wall_clock
@pytest.mark.parametrize("command_rate_hz", [100.0, 1000.0])
def test_a_streamed_ramp_in_realtime_pushes_with_the_bending_force(command_rate_hz):
    """In realtime the ripple depends on how late steps and commands are on the machine, so the
    0.25 mN bound is measured by `bench --ros` (doc/speed.md); here the bound is one that a
    drive stopping on each command (2.2 mN of ripple and more) cannot meet even on a quiet
    machine, and a following one meets even on a loaded one."""
    result = streamed_ramp("realtime", command_rate_hz, seconds=2.0)
    assert result.mean_force_n == pytest.approx(_pushing_force_n(), rel=0.10)
    assert result.ripple_n < 4 * RIPPLE_LIMIT_N


def test_the_fine_sine_streamed_at_100_hz_in_lockstep_gives_the_offline_backlash_and_peak_force():
    """Backlash and peak drive force within 5 % of offline simulation (2.945 mm, 0.271 N). The plant
    publishes every step (lockstep_outputs_per_command 10, the controller answering every tenth
    joint_states), so that the stick-slip spikes between the 100 Hz commands are seen, as offline."""
    result = streamed_sine("lockstep")
    assert result.outputs_lost == 0  # the plant waits for the controller: nothing to lose
    assert result.offline_backlash_m == pytest.approx(2.945e-3, rel=0.01)
    assert result.backlash_m == pytest.approx(result.offline_backlash_m, rel=0.05)
    assert result.peak_drive_force_n == pytest.approx(result.offline_peak_drive_force_n, rel=0.05)


@pytest.mark.wall_clock
def test_the_fine_sine_streamed_at_100_hz_in_realtime_gives_the_offline_backlash_and_peak_force():
    """From a controller in another process sending on the wall clock (+-30 % jitter): backlash
    within 5 % of offline simulation, as in lockstep. The peak drive force is one stick-slip spike
    whose height follows the jitter of the commands in the sine's first catch-up (without ROS,
    jitter alone moves it -0.9 to +6.7 % over six seeds); `bench --ros` measures it against 5 %
    (eight runs here: -0.7 to +4.2 %; beside the rest of the suite the backlash came out +5.8 % once,
    hence wall_clock). Here the bound is
    10 %, which a loop that squeezes the commands after a stall (a kernel loading at the first
    substep: +12.9 to +15.3 % in six runs) does not meet. Both are the medians of three runs: on
    this 2-core machine a single run's peak came out +10.3 and +10.8 % in two clean-clone CI runs
    (-0.5 to +5.2 % in six runs alone). The loop is measured on the joint_states and tip poses this
    process received: a run in which it lost some (held up longer than its queue) is not counted,
    and at most six are made."""
    results = []
    for _ in range(6):
        result = streamed_sine("realtime")
        if result.outputs_lost == 0:
            results.append(result)
        if len(results) == 3:
            break
    assert len(results) == 3, f"this process lost outputs of the sine in {6 - len(results)} of six runs: {result.line()}"
    offline = results[0]
    assert statistics.median(r.backlash_m for r in results) == pytest.approx(offline.offline_backlash_m, rel=0.05)
    assert statistics.median(r.peak_drive_force_n for r in results) == \
        pytest.approx(offline.offline_peak_drive_force_n, rel=0.10)
