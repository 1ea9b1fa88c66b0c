"""The ROS-free plant: how commands are followed (lone, streamed, velocity, force, the insertion range),
refusals, reset, faults, and the real-time pacer."""

import math
import re
import sys

import numpy as np
import pytest
from ruckig import ControlInterface, OutputParameter, Result, Ruckig, RuckigError

from flex_instrument_sim.analysis.run_outputs import summarise
from flex_instrument_sim.core.config import DriveLimits, load_scenario
from flex_instrument_sim.core.pacing import RealtimePacer
from flex_instrument_sim.core.simulation import Recorder, run_scenario
from flex_instrument_sim.physics import PAPER_MATERIALS, DriveMode, WireSection
from flex_instrument_sim.core import plant as plant_module
from flex_instrument_sim.core.plant import CommandRefused, CommandShaper, Disabled, Plant
from flex_instrument_sim.interface import cdr
from flex_instrument_sim.interface.table import apply_command, apply_state_command, operating_state, port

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
    assert max(x) == 0.05  # no overshoot


def test_a_step_inside_a_stream_is_reached_as_one_move_without_overshoot():
    """A 10 mm/s stream at 100 Hz that steps by 2.5 mm (a backlash compensator's jump), then
    carries on: the step is one move onto the new value, not a burst of stream speed past it."""
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    x, commanded = [], []
    for k in range(1000):
        t = k * 1e-3
        if k % 10 == 0:
            value = 0.010 * t + (0.0025 if t >= 0.3 else 0.0)
            if t < 0.3 or t >= 0.6:
                shaper.accept(DriveMode.POSITION, min(value, 0.010 * 0.3 + 0.0025), t)
            elif k == 300:
                shaper.accept(DriveMode.POSITION, value, t)  # the step, then the stream pauses
            commanded.append(value)
        x.append(shaper.setpoint(t, 1e-3, shaper.reference_m, shaper.reference_speed_m_s).value)
    stepped_to = 0.010 * 0.3 + 0.0025
    assert max(x[300:600]) <= stepped_to + 1e-12  # no overshoot past the step's value
    assert x[599] == stepped_to


def test_velocity_command_times_out_to_rest():
    shaper = CommandShaper(LIMITS, 0.2, 0.0)
    shaper.accept(DriveMode.VELOCITY, 0.05, 0.0)
    x = _follow(shaper, 0.6)
    assert x[150] - x[149] == pytest.approx(0.05e-3)        # cruising at the command at 0.15 s
    assert x[-1] - x[-2] == 0.0                              # at rest after 0.2 s + 0.05 s of braking
    assert x[-1] == pytest.approx(0.05 * 0.2, rel=0.05)     # about 10 mm travelled


def _derivatives(x: list[float], start_m: float, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed, acceleration and jerk of a drive at rest at start_m before x, by finite differences."""
    path = np.concatenate([[start_m] * 3, x])
    return np.diff(path)[2:] / dt, np.diff(path, 2)[1:] / dt**2, np.diff(path, 3) / dt**3


def test_velocity_step_ramps_within_accel_and_jerk_and_back_to_rest_when_stale():
    shaper = CommandShaper(LIMITS, 0.2, 0.0)
    shaper.accept(DriveMode.VELOCITY, 0.05, 0.0)
    x = _follow(shaper, 0.6)
    speed, accel, jerk = _derivatives(x, 0.0)
    assert np.max(np.abs(accel)) <= LIMITS.max_accel_m_s2 + 1e-6
    assert np.max(np.abs(jerk)) <= LIMITS.max_jerk_m_s3 + 1e-3
    # up in 0.05 s at max_accel plus 0.01 s of jerk; then cruising exactly, without chatter
    assert np.all(speed[:59] < 0.05) and np.all(np.abs(speed[61:200] - 0.05) < 1e-12)
    assert np.all(speed[-100:] == 0.0)  # stale after 0.2 s: at rest 0.06 s later


def test_force_step_ramps_at_the_rate_from_the_drive_force():
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    shaper.accept(DriveMode.FORCE, 0.5, 0.0)
    forces = [shaper.setpoint(k * 1e-3, 1e-3, 0.0, 0.0, drive_force_n=0.1).value for k in range(60)]
    step = LIMITS.max_force_rate_n_s * 1e-3  # 10 mN a step: 0.1 N to 0.5 N in 40 ms
    assert forces[0] == pytest.approx(0.1 + step)
    assert np.allclose(np.diff(forces[:40]), step) and forces[39] == pytest.approx(0.5)
    assert forces[40:] == [0.5] * 20


def _stream(rate_hz: float, seconds: float, jitter: float = 0.3, seed: int = 1) -> np.ndarray:
    """Send times of a controller at rate_hz, each jittered by up to +-jitter of its period."""
    period = 1.0 / rate_hz
    count = int(seconds * rate_hz) + 1
    sends = (np.arange(count) + np.random.default_rng(seed).uniform(-jitter, jitter, count)) * period
    return np.maximum(sends, 0.0)


@pytest.mark.parametrize("rate_hz, jitter, straight", [(100.0, 0.0, True), (100.0, 0.3, True), (1000.0, 0.3, True),
                                                       (100.0, 0.3, False)])
def test_a_stream_is_followed_within_micrometres_of_a_drive_that_replans_every_step(rate_hz, jitter, straight, monkeypatch):
    """The drive plans a new move only when a stream's line has left the move under way by
    _REPLAN_TOLERANCE (0.1 um): its reference stays within 3 um (0.03 of a command period's travel)
    of a drive that plans at every step, for a straight 10 mm/s stream and the 10 mm, 1 Hz sine,
    sent on time or jittered by +-30 % of their period (seen: 2.2, 0.37, 0.08 and 0 um); a
    straight stream sent on time (the scenario driver's) needs 2 plans instead of one a step (a
    jittered one's fit bends at each command)."""
    def position_m(t: float) -> float:
        return 0.010 * t if straight else 0.01 * math.sin(2.0 * math.pi * t)

    def follow() -> tuple[list[float], int]:
        shaper, plans = CommandShaper(LIMITS, 0.5, 0.0), []
        start = shaper._start
        monkeypatch.setattr(shaper, "_start", lambda *args: plans.append(args) or start(*args))
        sends, x = iter(_stream(rate_hz, 2.0, jitter)), []
        send = next(sends)
        for k in range(2000):
            t = k * 1e-3
            while send is not None and send <= t + 1e-12:
                shaper.accept(DriveMode.POSITION, position_m(send), t)
                send = next(sends, None)
            x.append(shaper.setpoint(t, 1e-3, shaper.reference_m, shaper.reference_speed_m_s).value)
        return x, len(plans)

    assert plant_module._REPLAN_TOLERANCE == 1e-7
    followed, plans = follow()
    monkeypatch.setattr(plant_module, "_REPLAN_TOLERANCE", -1.0)
    every_step, plans_every_step = follow()
    assert plans_every_step >= 0.85 * len(followed)
    assert np.max(np.abs(np.subtract(followed, every_step))) <= 3e-6
    assert np.max(np.abs(followed)) > 0.009
    if straight and jitter == 0.0:
        assert plans < 0.05 * plans_every_step


def test_a_stream_that_stops_arriving_stops_smoothly_on_its_last_command():
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    sends, x = iter(_stream(100.0, 0.5)), []
    send, last = next(sends), None
    for k in range(1000):
        t = k * 1e-3
        while send is not None and send <= t:
            last = 0.010 * send  # 10 mm/s, then nothing after 0.5 s
            shaper.accept(DriveMode.POSITION, last, t)
            send = next(sends, None)
        x.append(shaper.setpoint(t, 1e-3, shaper.reference_m, shaper.reference_speed_m_s).value)
    speed, accel, jerk = _derivatives(x, 0.0)
    assert np.max(np.abs(accel)) <= LIMITS.max_accel_m_s2 + 1e-6
    assert np.max(np.abs(jerk)) <= LIMITS.max_jerk_m_s3 + 1e-3
    # on for 2 stream_smoothing_s (40 ms) before the stream counts as stopped, then braking within
    # response_time_s (30 ms): 0.49 mm past the last command at most, and back onto it
    assert max(x) - last < 0.010 * (2 * LIMITS.stream_smoothing_s + LIMITS.response_time_s)
    assert x[-1] == last and np.all(speed[-200:] == 0.0)


def test_the_insertion_range_is_never_left_by_a_stream_a_velocity_or_a_force():
    high = LIMITS.max_insertion_m
    shaper = CommandShaper(LIMITS, 0.5, high - 0.02)
    for k in range(1000):  # 50 mm/s at 1 kHz, up to the end of the range (at 0.4 s) and held there
        t = k * 1e-3
        shaper.accept(DriveMode.POSITION, min(high - 0.02 + 0.05 * t, high), t)
        assert shaper.setpoint(t, 1e-3, shaper.reference_m, shaper.reference_speed_m_s).value <= high
    assert shaper.reference_m == high
    shaper.reset(high - 0.01)
    shaper.accept(DriveMode.VELOCITY, LIMITS.max_speed_m_s, 0.0)
    x = _follow(shaper, 0.5)
    assert max(x) <= high and x[-1] == high
    _, accel, jerk = _derivatives(x, high - 0.01)
    assert np.max(np.abs(accel)) <= LIMITS.max_accel_m_s2 + 1e-6 and np.max(np.abs(jerk)) <= LIMITS.max_jerk_m_s3 + 1e-3
    # a force drives the wire freely (31 m/s^2 here): the drive takes over in time and holds at the end
    scenario = load_scenario("insertion_arc_mu0", {"initial": {"shape": "centre_line", "insertion_m": 0.3},
                                                   "drive": {"profile": [{"hold": {"duration_s": 1.0}}],
                                                             "max_insertion_m": 0.35}})
    plant = Plant(scenario, 1e-3)
    plant.command(DriveMode.FORCE, 0.05)
    reached = []
    for _ in range(500):
        assert plant.step()
        reached.append(plant.model.insertion_m)
    assert max(reached) <= 0.35 and reached[-1] == 0.35


EI_OVER_2R2_N = WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.5e-3).bending_stiffness_nm2 / (2 * 0.5**2)


def _streamed(plant: Plant, sends: np.ndarray, position_m, seconds: float, record=None) -> None:
    """Step the plant for seconds, sending position_m(send time) at each send time as it comes."""
    pending = iter(sends)
    send = next(pending, None)
    for _ in range(int(round(seconds / plant.time_step_s))):
        while send is not None and send <= plant.time_s + 1e-12:
            plant.command(DriveMode.POSITION, position_m(send))
            send = next(pending, None)
        assert plant.step(), plant.fault
        if record is not None:
            record(plant.output())


@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
def test_a_streamed_ramp_is_pushed_with_the_bending_force_and_no_ripple(rate_hz):
    """A controller streams a steady 10 mm/s ramp at rate_hz (send times jittered +-30 %) while the
    tip is 0.2 m into the frictionless arc: after a settling second the drive force is EI/(2R^2)
    (1.228 mN) within 10 %, its ripple (std) below 0.25 mN (offline, with the ramp set every step:
    1.175 mN, 0.005 mN; a drive stopping on each command: 2.2 and 2.5 mN of ripple), and the drive
    trails the ramp by less than one command period of it."""
    assert EI_OVER_2R2_N == pytest.approx(1.228e-3, rel=1e-3)
    start_m, speed_m_s, seconds = 0.3, 0.010, 4.0
    scenario = load_scenario("insertion_arc_mu0", {"initial": {"shape": "centre_line", "insertion_m": start_m},
                                                   "drive": {"profile": [{"hold": {"duration_s": seconds}}]}})
    plant = Plant(scenario, scenario.solver.time_step_s)
    force, lag = [], []

    def record(out):
        if out.time_s > 1.0:
            force.append(out.drive_force_n[0])
            lag.append(start_m + speed_m_s * out.time_s - out.insertion_m)

    _streamed(plant, _stream(rate_hz, seconds), lambda t: start_m + speed_m_s * t, seconds, record)
    assert np.mean(force) == pytest.approx(EI_OVER_2R2_N, rel=0.10)
    assert np.std(force) < 0.25e-3
    assert np.max(np.abs(lag)) < speed_m_s / rate_hz


def test_the_fine_sine_streamed_at_100_hz_is_followed_with_the_offline_backlash_and_peak_force():
    """The paper's fine manipulation in the Bezier tube, mu = 0.5 (fine_bezier_mu05: a 10 mm, 1 Hz
    sine), settled fully inserted as in test/physics/test_paper_checks.py, sent as position
    commands at 100 Hz (+-30 % jitter): backlash and peak drive force within 5 % of the offline
    run that sets the sine every step (2.945 mm, 0.271 N), and, past the sine's first second, the
    drive within 0.3 mm of the commanded sine (5 ms at its peak speed; a drive stopping on each
    command trailed it by 2.3 mm with the same backlash and peak). About 2 s of CPU."""
    scenario = load_scenario("fine_bezier_mu05", {
        "initial": {"shape": "centre_line", "insertion_m": 1.0},
        "drive": {"profile": [{"hold": {"duration_s": 0.5}}, {"sine": {"amplitude_m": 0.01, "frequency_hz": 1.0, "cycles": 3}}]},
        "output": {"every_n_steps": 1},
    })
    offline = summarise(scenario, run_scenario(scenario))
    plant = Plant(scenario, scenario.solver.time_step_s)
    recorder = Recorder(plant.model, int(scenario.duration_s / plant.time_step_s) + 2)
    recorder.add(plant.output())
    _streamed(plant, _stream(100.0, scenario.duration_s), lambda t: scenario.drive.setpoint(t).value,
              scenario.duration_s, recorder.add)
    series = recorder.series()
    streamed = summarise(scenario, series)
    past = series["time_s"] >= 1.5
    commanded = [scenario.drive.setpoint(t).value for t in series["time_s"][past]]
    assert np.max(np.abs(series["insertion_m"][past] - commanded)) < 0.3e-3
    assert offline["backlash_m"] == pytest.approx(2.945e-3, rel=0.01)
    assert streamed["backlash_m"] == pytest.approx(offline["backlash_m"], rel=0.05)
    assert streamed["peak_drive_force_n"] == pytest.approx(offline["peak_drive_force_n"], rel=0.05)


def _kernel_overloads() -> dict[str, int]:
    """How many compiled versions each numba kernel of the physics package has loaded."""
    from numba.core.dispatcher import Dispatcher

    return {f"{module.__name__}.{name}": len(value.overloads)
            for module in list(sys.modules.values()) if module.__name__.startswith("flex_instrument_sim.physics")
            for name, value in vars(module).items() if isinstance(value, Dispatcher)}


def test_a_new_plant_has_loaded_every_kernel_its_steps_call():
    """A kernel loads from numba's cache at its first call, ~35 ms: the first step that needed
    substeps (0.666 s into the fine sine below) stalled the real-time loop by that much, and the
    streamed fine sine through ROS peaked 14 % high. A plant loads them all when it is made: its
    steps, with substeps, and outputs load nothing more."""
    scenario = load_scenario("fine_bezier_mu05", {
        "initial": {"shape": "centre_line", "insertion_m": 1.0},
        "drive": {"profile": [{"hold": {"duration_s": 0.5}}, {"sine": {"amplitude_m": 0.01, "frequency_hz": 1.0}}]},
    })
    plant = Plant(scenario, scenario.solver.time_step_s)
    loaded = _kernel_overloads()
    substeps = 0
    while plant.time_s < 0.7:
        plant.command(DriveMode.POSITION, scenario.drive.setpoint(plant.time_s).value)
        plant.step()
        substeps = max(substeps, plant.output().substeps)
    assert substeps > 1, "the steps did not need substeps: the check would not see their kernels"
    assert plant.fault is None
    assert _kernel_overloads() == loaded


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


def _steps_to_the_goal(shaper: CommandShaper, most: int = 100) -> list[float]:
    """The positions of the shaper's ruckig steps along its plan until it has finished (asserted,
    within `most` steps, at the goal, 0 in the plan's frame)."""
    positions = []
    for _ in range(most):
        finished = shaper._step() == Result.Finished
        positions.append(shaper._out.new_position[0])
        if finished:
            break
    assert finished and positions[-1] == pytest.approx(0.0, abs=1e-12)
    return positions


def test_a_state_on_the_boundary_of_ruckigs_profiles_is_planned_and_reached():
    """The state a fast-mode plant's drive reached in `bench --ros` (braking at max_jerk to rest,
    v = a^2 / (2 max_jerk), 0.2 mm before a stream's last command), on which ruckig 0.19 itself fails."""
    position_m, speed_m_s, accel_m_s2 = -0.0002032953825325534, 0.001696972201766443, -0.5825756949558473
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    shaper.reference_accel_m_s2 = accel_m_s2
    plan = shaper._start(None, ControlInterface.Position, position_m, speed_m_s, 0.03)
    plan.max_velocity, plan.min_velocity = [LIMITS.max_speed_m_s], [-LIMITS.max_speed_m_s]
    assert plan.max_jerk == [100.0] and plan.max_acceleration == [1.0]
    with pytest.raises(RuckigError, match="error in step 1"):
        Ruckig(1, 1e-3).update(plan, OutputParameter(1))
    positions = _steps_to_the_goal(shaper)
    assert position_m < min(positions) and max(positions) <= 1e-12  # toward the goal, without overshoot


def test_a_state_at_rest_where_the_move_just_reaches_max_accel_is_planned_and_reached():
    """The state a fast-mode plant's drive reached in `bench --ros` (at rest 2 max_accel^3 /
    max_jerk^2 = 0.2 mm before the goal, the distance whose move just reaches max_accel, to 6e-21 m),
    on which ruckig 0.19 fails with the acceleration moved too; the position moved by 1e-9 of
    itself is planned."""
    position_m = -0.00020000000000000573
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    plan = shaper._start(None, ControlInterface.Position, position_m, 0.0, 0.03)
    plan.max_velocity, plan.min_velocity = [LIMITS.max_speed_m_s], [-LIMITS.max_speed_m_s]
    assert 2.0 * LIMITS.max_accel_m_s2 ** 3 / LIMITS.max_jerk_m_s3 ** 2 == pytest.approx(-position_m, rel=1e-15)
    for accel_m_s2 in (0.0, 1e-12):
        plan.current_acceleration = [accel_m_s2]
        with pytest.raises(RuckigError, match="error in step 1"):
            Ruckig(1, 1e-3).update(plan, OutputParameter(1))
    plan.current_acceleration = [0.0]
    positions = _steps_to_the_goal(shaper)
    # toward the goal all the way (to 1e-15 m: the last steps wiggle by 1e-20), in the 0.04 s the move takes
    assert position_m < positions[0] and all(b >= a - 1e-15 for a, b in zip(positions, positions[1:]))
    assert len(positions) == 41 and positions[-1] <= 1e-12


def test_every_state_at_rest_within_ulps_of_the_max_accel_distance_is_planned():
    """2000 drives at rest within 8 ulps of 2 max_accel^3 / max_jerk^2 before the goal, limits and
    minimum durations drawn at random (seeded): ruckig alone fails on a good share of them, the
    shaper's retry (_off_the_boundary) plans every one."""
    rng = np.random.default_rng(20261218)
    raw_failures = 0
    for _ in range(2000):
        max_accel, max_jerk = rng.uniform(0.2, 5.0), rng.uniform(20.0, 500.0)
        distance_m = 2.0 * max_accel ** 3 / max_jerk ** 2 * (1.0 + int(rng.integers(-8, 9)) * 2.0 ** -52)
        limits = DriveLimits(max_speed_m_s=10.0, max_accel_m_s2=max_accel, max_jerk_m_s3=max_jerk,
                             min_insertion_m=-0.1, max_insertion_m=2.0, max_force_n=1.0)
        shaper = CommandShaper(limits, 0.5, 0.0)
        plan = shaper._start(None, ControlInterface.Position, -distance_m, 0.0, [None, 0.03, rng.uniform(0.0, 0.1)][
            int(rng.integers(3))])
        plan.max_velocity, plan.min_velocity = [10.0], [-10.0]
        try:
            Ruckig(1, 1e-3).update(plan, OutputParameter(1))
        except RuckigError:
            raw_failures += 1
        assert plant_module._off_the_boundary(Ruckig(1, 1e-3).update, plan, OutputParameter(1)) in (
            Result.Working, Result.Finished)
    assert raw_failures > 200


def test_a_ruckig_failure_that_remains_names_the_state_it_failed_on():
    shaper = CommandShaper(LIMITS, 0.5, 0.0)
    plan = shaper._start(None, ControlInterface.Position, -0.001, 0.0, 0.03)
    plan.max_velocity, plan.min_velocity = [-1.0], [1.0]  # a range ruckig refuses, nudged or not
    with pytest.raises(RuckigError) as failure:
        shaper._step()
    assert "current_position [-0.001" in str(failure.value) and "max_velocity [-1.0]" in str(failure.value)
    assert "\n" not in str(failure.value)


def test_a_drive_that_cannot_plan_faults_the_plant_until_reset(monkeypatch):
    plant = Plant(load_scenario("insertion_arc_mu0.yaml"), 1e-3)
    assert plant.step()

    def fail(*_):
        raise RuckigError("error in step 1")
    monkeypatch.setattr(plant.shaper, "setpoint", fail)
    assert not plant.step()
    assert "trajectory generator (ruckig) failed at t = 0.001000 s: error in step 1" in plant.fault
    assert plant.steps == 1
    monkeypatch.undo()
    plant.reset()
    assert plant.step()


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


def test_a_move_is_busy_until_it_arrives_without_overshoot_and_setpoint_js_is_the_shapers_reference():
    plant = Plant(load_scenario("insertion_arc_mu0.yaml"), 1e-3)
    plant.command(DriveMode.POSITION, 0.010, move=True)
    assert plant.moving
    references, setpoints = [], []
    while plant.moving:
        assert plant.step() and plant.steps < 1000
        references.append(plant.shaper.reference_m)
        setpoints.append(plant.output().drive_setpoint[0])
    # 10 mm at 1 m/s^2 (max 0.1 m/s, 100 m/s^3): 0.21 s; never past the goal; the drive's reference
    assert 0.2 < plant.time_s < 0.25 and max(references) == 0.010 and references[-1] == 0.010
    assert [s[0] for s in setpoints] == references and setpoints[-1][1] == 0.0
    assert setpoints[-1][2] == plant.output().drive_force_n[0]  # position-driven: the effort is the drive's force
    plant.command(DriveMode.POSITION, 0.012)  # a stream's command is no move
    assert not plant.moving


def test_disable_holds_where_the_drive_is_and_refuses_motion_until_enable():
    plant = Plant(load_scenario("insertion_arc_mu0.yaml"), 1e-3)
    plant.command(DriveMode.VELOCITY, 0.02)
    for _ in range(100):
        plant.step()
    plant.disable()
    with pytest.raises(Disabled, match="disabled"):
        plant.command(DriveMode.POSITION, 0.0)
    for _ in range(300):
        plant.step()
    held = plant.output().insertion_m
    for _ in range(100):
        plant.step()
    # braked from 20 mm/s within 1 m/s^2 (0.2 mm further at most) and held there
    assert 0.002 < held < 0.0023 and plant.output().insertion_m == held
    plant.enable()
    plant.command(DriveMode.POSITION, 0.0)
    for _ in range(500):
        plant.step()
    assert abs(plant.output().insertion_m) < 1e-9


def test_crtk_operating_state_is_fault_on_a_fault_and_a_reset_state_command_clears_it():
    scenario = load_scenario("insertion_arc_mu0.yaml", {"solver": {"max_iterations": 1, "max_substep_halvings": 0}})
    plant = Plant(scenario, 1e-3)
    assert operating_state(plant, paused=False) == "ENABLED" and operating_state(plant, paused=True) == "PAUSED"
    plant.command(DriveMode.FORCE, 1.0)  # 1 N on a free wire: Newton cannot converge in one iteration
    while plant.step():
        assert plant.steps < 1000
    assert operating_state(plant, paused=False) == "FAULT"
    apply_state_command(plant, "reset")
    assert plant.fault is None and operating_state(plant, paused=False) == "ENABLED"
    apply_state_command(plant, "disable")
    assert operating_state(plant, paused=True) == "DISABLED"


def _unnamed_joint_state(velocities) -> bytes:
    """A sensor_msgs/JointState as crtk_python_client fills servo_jv: no names, velocities alone."""
    layout = cdr.LayoutBuilder().header("").uint32(0).uint32(0).uint32(len(velocities)).doubles(len(velocities)) \
        .uint32(0).build()
    return layout.encode(velocities, 0.0)


def test_servo_jv_expires_after_command_timeout_as_insertion_velocity_cmd_does():
    plant = Plant(load_scenario("insertion_arc_mu0.yaml"), 1e-3, command_timeout_s=0.1)
    assert apply_command(plant, port("servo_jv"), _unnamed_joint_state([0.01])) == 1
    for _ in range(80):
        plant.step()
    assert plant.output().node_velocities_m_s[0, 0] == pytest.approx(0.01, abs=1e-9)
    for _ in range(300):
        plant.step()
    assert plant.output().node_velocities_m_s[0, 0] == 0.0  # a client that died leaves no drive moving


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
    hiccup_s = clock.now
    clock.now += 3e-3                        # one 3 ms hiccup: late, then caught up in a few steps
    # a command arriving 2 ms into it is due 2 ms of plant time after the step under way
    assert pacer.lag_s(hiccup_s + 2e-3) == pytest.approx(pacer.lag_s(hiccup_s) + 2e-3)
    assert pacer.lag_s(hiccup_s + 2e-3) == pytest.approx(pacer.lag_s() - 1e-3)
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

