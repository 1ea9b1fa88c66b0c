"""The ROS-free plant: command shaping, refusals, reset, faults, and the real-time pacer."""

import math
import re

import pytest

from flex_instrument_sim.core.config import DriveLimits, load_scenario
from flex_instrument_sim.core.pacing import RealtimePacer
from flex_instrument_sim.physics import DriveMode
from flex_instrument_sim.core.plant import CommandRefused, CommandShaper, Plant

LIMITS = DriveLimits(max_speed_m_s=0.1, max_accel_m_s2=1.0, min_insertion_m=-0.1, max_insertion_m=2.0, max_force_n=1.0)


def _follow(shaper: CommandShaper, seconds: float, dt: float = 1e-3) -> list[float]:
    positions, t = [], 0.0
    for _ in range(int(round(seconds / dt))):
        positions.append(shaper.setpoint(t, dt, shaper.reference_m, shaper.reference_speed_m_s).value)
        t += dt
    return positions


def test_position_jump_is_shaped_by_speed_and_acceleration_and_stops_on_target():
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    shaper.accept(DriveMode.POSITION, 0.05, 0.0)
    x = _follow(shaper, 1.0)
    v = [(b - a) / 1e-3 for a, b in zip([0.0] + x[:-1], x)]
    acc = [(b - a) / 1e-3 for a, b in zip([0.0] + v[:-1], v)]
    assert max(abs(s) for s in v) <= 0.1 + 1e-12
    assert max(abs(a) for a in acc) <= 1.0 + 1e-9
    # trapezoid: 0.1 s up to 0.1 m/s (5 mm), 0.4 s cruise, 0.1 s down: there by 0.6 s, exactly.
    assert x[-1] == 0.05
    assert x[int(0.5 / 1e-3)] < 0.05
    assert x[int(0.62 / 1e-3)] == 0.05


def test_velocity_command_times_out_to_rest():
    shaper = CommandShaper(LIMITS, 0.2, 0.0)
    shaper.accept(DriveMode.VELOCITY, 0.05, 0.0)
    x = _follow(shaper, 0.6)
    assert x[150] - x[149] == pytest.approx(0.05e-3)        # cruising at the command at 0.15 s
    assert x[-1] - x[-2] == 0.0                              # at rest after 0.2 s + 0.05 s of braking
    assert x[-1] == pytest.approx(0.05 * 0.2, rel=0.05)     # about 10 mm travelled


@pytest.mark.parametrize("mode, value, words", [
    (DriveMode.POSITION, math.nan, "not a finite number"),
    (DriveMode.VELOCITY, math.inf, "not a finite number"),
    (DriveMode.POSITION, 3.0, "outside the insertion range [-0.1, 2] m"),
    (DriveMode.VELOCITY, -0.2, "exceeds max_speed 0.1 m/s"),
    (DriveMode.FORCE, 1.5, "exceeds max_force 1 N"),
])
def test_bad_commands_are_refused_and_the_last_good_one_kept(mode, value, words):
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    good = shaper.accept(DriveMode.POSITION, 0.01, 0.0)
    with pytest.raises(CommandRefused, match=re.escape(words)):
        shaper.accept(mode, value, 0.1)
    assert shaper.command is good


def test_plant_clock_is_monotonic_across_reset_and_a_fault_holds_until_reset():
    scenario = load_scenario("insertion_arc_mu0.yaml", {"solver": {"max_iterations": 1, "max_substep_halvings": 0}})
    plant = Plant(scenario, 1e-3)
    plant.command(DriveMode.FORCE, 1.0)   # 1 N on a free wire: Newton cannot converge in one iteration
    while plant.step():
        assert plant.steps < 1000
    assert plant.fault is not None and "did not converge" in plant.fault
    held = plant.output()
    assert not plant.step()
    assert plant.output().time_s == held.time_s
    plant.reset()
    assert plant.fault is None and plant.time_s == held.time_s
    assert plant.step() and plant.time_s > held.time_s
    assert plant.output().insertion_m == pytest.approx(0.0, abs=1e-9)


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def test_pacer_counts_misses_catches_up_and_resyncs_when_hopelessly_behind():
    clock = FakeClock()
    pacer = RealtimePacer(1e-3, 1.0, max_catch_up_steps=5, clock=clock, sleep=clock.sleep)
    for _ in range(10):                      # on time: each step takes 0.2 ms
        pacer.wait_until_due()
        clock.now += 0.2e-3
        pacer.step_done()
    assert pacer.deadline_misses == 0 and abs(pacer.lag_s()) <= 1e-3
    clock.now += 3e-3                        # one 3 ms hiccup: late, then caught up in a few steps
    pacer.step_done()
    for _ in range(10):
        pacer.wait_until_due()
        clock.now += 0.2e-3
        pacer.step_done()
    assert pacer.resyncs == 0 and 1 <= pacer.deadline_misses <= 5
    assert pacer.lag_s() <= 1e-3
    clock.now += 50e-3                       # 50 ms stall: dropped, not chased
    pacer.step_done()
    assert pacer.resyncs == 1 and pacer.lost_wall_s == pytest.approx(50e-3, rel=0.1)
    assert pacer.simulated_behind_s() == pytest.approx(50e-3, rel=0.1)  # the dropped time stays visible
    misses = pacer.deadline_misses
    for _ in range(10):
        pacer.wait_until_due()
        clock.now += 0.2e-3
        pacer.step_done()
    assert pacer.deadline_misses == misses
