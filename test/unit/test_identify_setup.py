"""What `identify` checks before anything runs, and the pieces it is built of: the sampled drive
profile, a scenario driven by it, MEASURED read into arrays, the comparison's moving average, the
keys and their bounds, and the command's one-line refusals (exit 2)."""

import math

import numpy as np
import pytest

from flex_instrument_sim.analysis.comparison import Target, moving_average, residual
from flex_instrument_sim.analysis.measured import MeasuredError, load_measured
from flex_instrument_sim.apps.cli import main
from flex_instrument_sim.apps.errors import IdentifyError
from flex_instrument_sim.apps.fit_keys import Bounds, fit_keys, parse_bounds
from flex_instrument_sim.core.config import ConfigError, load_scenario, resolve_config
from flex_instrument_sim.physics import DriveMode, SampledProfile

BASE = "fine_arc_settled"


@pytest.fixture(scope="module")
def base():
    return load_scenario(BASE)


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(map(str, row)) + "\n" for row in rows))
    return path


def _sine_rows(samples=50):
    t = np.linspace(0.0, 0.49, samples)
    return [[ti, 1.0 + 0.01 * math.sin(2 * math.pi * ti), 0.01 * math.cos(2 * math.pi * ti), 0.005 * ti] for ti in t]


def test_a_sampled_profile_replays_a_sine_sampled_at_100_hz_with_a_continuous_velocity():
    """The case's sine (10 mm, 1 Hz about 1 m) sampled every 10 ms, read at the solver's 1 ms steps as
    the drive reads it: positions within 1 nm of the sine, each step's velocity within 1 um/s of the
    sine's over that step, and through the reversals (0.25 s, 0.75 s) the velocity changes from step
    to step by no more than the sine's acceleration allows (within 1 %). Linear interpolation held
    it for ten steps and then jumped by 3.9 mm/s."""
    amplitude_m, omega, step_s = 0.010, 2.0 * math.pi, 0.001

    def sine(t):
        return 1.0 + amplitude_m * np.sin(omega * t)

    samples_s = np.arange(0.0, 1.0 + 1e-9, 0.01)
    profile = SampledProfile(samples_s, sine(samples_s))
    steps_s = np.arange(0.0, 1.0 + 1e-9, step_s)
    replayed = np.array([profile.setpoint(t).value for t in steps_s])
    assert np.abs(replayed - sine(steps_s)).max() < 1e-9
    velocity = np.diff(replayed) / step_s
    assert np.abs(velocity - np.diff(sine(steps_s)) / step_s).max() < 1e-6
    reversal = np.abs(steps_s[1:] - 0.25) < 0.05
    assert velocity[reversal].max() > 0.0 > velocity[reversal].min()  # it turns there
    assert np.abs(np.diff(velocity[reversal])).max() < 1.01 * amplitude_m * omega**2 * step_s


def test_a_sampled_profile_holds_its_ends_and_draws_a_line_through_two_samples():
    profile = SampledProfile(np.array([0.0, 1.0, 3.0]), np.array([1.0, 1.2, 1.0]))
    assert profile.duration_s == 3.0
    assert profile.setpoint(0.5).mode is DriveMode.POSITION
    assert [profile.setpoint(t).value for t in (-1.0, 0.0, 1.0, 3.0, 5.0)] == pytest.approx([1.0, 1.0, 1.2, 1.0, 1.0])
    assert profile.setpoint(2.0).value == pytest.approx(1.2)  # three samples: the parabola through them
    assert SampledProfile([0.0, 2.0], [1.0, 1.2]).setpoint(0.5).value == pytest.approx(1.05)
    assert not profile.time_s.flags.writeable


@pytest.mark.parametrize("time_s, insertion_m, message", [
    ([0.0, 1.0], [1.0], "same count"),
    ([0.5, 1.0], [1.0, 1.0], "time_s[0] = 0.5 must be 0"),
    ([0.0, 1.0, 1.0], [1.0, 1.0, 1.0], "time_s[2] = 1.0 does not come after time_s[1] = 1.0"),
    ([0.0, 1.0], [1.0, math.nan], "insertion_m[1] = nan is not a finite number"),
])
def test_a_sampled_profile_refuses_samples_it_cannot_replay(time_s, insertion_m, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        SampledProfile(time_s, insertion_m)


def test_a_scenario_driven_by_samples_starts_at_the_first_and_stays_in_the_insertion_range(base):
    driven = base.driven_by(SampledProfile([0.0, 1.0], [0.9, 0.95]))
    assert driven.initial.insertion_m == 0.9 and driven.initial.shape is base.initial.shape
    assert driven.duration_s == 1.0 and driven.drive.setpoint(0.5).value == pytest.approx(0.925)
    assert driven.friction == base.friction and base.duration_s == 2.0  # the base is left as it was
    with pytest.raises(ConfigError, match=r"reaches 1.3 m at 1 s \(sample 1\), outside the insertion range: "
                                          r"allowed \[-0.1, 1.1\] m"):
        base.driven_by(SampledProfile([0.0, 1.0], [1.0, 1.3]))


def test_a_csv_is_read_with_its_own_columns_or_simulates(tmp_path, base):
    rows = _sine_rows()
    own = load_measured(_csv(tmp_path / "own.csv", ["time_s", "insertion_m", "drive_force_n", "tip_travel_m"],
                             [[r[0] + 2.0, *r[1:]] for r in rows]), base.tube)
    assert own.time_s[0] == 0.0 and own.time_s[-1] == pytest.approx(0.49)  # from the first sample
    assert set(own.outputs()) == {"drive_force_n", "tip_travel_m"}
    simulated = load_measured(_csv(tmp_path / "timeseries.csv", ["time_s", "insertion_m", "drive_force_x_n", "other"],
                                   [r[:3] + [7] for r in rows]), base.tube)
    assert set(simulated.outputs()) == {"drive_force_n"} and simulated.tip_travel_m is None
    assert simulated.drive_force_n == pytest.approx(own.drive_force_n)


@pytest.mark.parametrize("header, rows, message", [
    (["time_s", "insertion_m"], [[0, 1], [1, 1], [2, 1]],
     "has no column one of drive_force_n, tip_travel_m (its columns: time_s, insertion_m)"),
    (["time_s", "drive_force_n"], [[0, 1], [1, 2], [2, 1]], "has no column insertion_m"),
    (["time_s", "insertion_m", "drive_force_n"], [[0, 1, 0.1], [1, "oops", 0.2], [2, 1, 0.1]],
     "line 3: insertion_m = 'oops' is not a finite number"),
    (["time_s", "insertion_m", "drive_force_n"], [[0, 1, 0.1], [1, 1, 0.2], [1, 1, 0.1]],
     "sample 2 at 1 s does not come after the one before it"),
    (["time_s", "insertion_m", "tip_travel_m"], [[0, 1, 0.1], [1, 1, 0.1], [2, 1, 0.1]],
     "tip_travel_m does not vary (all 0.1)"),
    (["time_s", "insertion_m", "drive_force_n"], [[0, 1, 0.1], [1, 1, 0.2]], "has 2 samples"),
])
def test_a_csv_without_what_is_needed_is_refused_naming_it(tmp_path, base, header, rows, message):
    with pytest.raises(MeasuredError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_measured(_csv(tmp_path / "bad.csv", header, rows), base.tube)


def test_a_moving_average_keeps_a_line_inside_and_is_none_at_zero():
    t = np.linspace(0.0, 1.0, 101)
    line = 2.0 * t + 1.0
    assert moving_average(t, line, 0.1)[10:-10] == pytest.approx(line[10:-10])
    assert moving_average(t, line, 0.0) is line
    assert moving_average(t, np.sign(np.sin(40 * t)), 0.2).std() < 0.2  # a fast square wave averages out


def test_the_residual_is_zero_for_the_measurement_itself_and_grows_with_the_difference(tmp_path, base):
    from flex_instrument_sim.core.simulation import TimeSeries

    rows = np.array(_sine_rows())
    measured = load_measured(_csv(tmp_path / "m.csv", ["time_s", "insertion_m", "drive_force_n", "tip_travel_m"],
                                  rows.tolist()), base.tube)
    target = Target.of(measured, 0.05)

    def series(force_offset_n):
        columns = {"time_s": rows[:, 0], "drive_force_x_n": rows[:, 2] + force_offset_n,
                   "tip_arc_length_m": rows[:, 3] + 0.7}  # travel counts from the first sample
        return TimeSeries(columns, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))

    assert residual(target.nrms(series(0.0))) == pytest.approx(0.0, abs=1e-12)
    off = target.nrms(series(target.scales["drive_force_n"]))  # one standard deviation off throughout
    assert off == pytest.approx({"drive_force_n": 1.0, "tip_travel_m": 0.0}, abs=1e-9)
    assert residual(off) == pytest.approx(math.sqrt(0.5))


def test_keys_take_their_default_bounds_or_those_given(base):
    path = resolve_config(BASE)
    mu, stiffness, diameter = fit_keys(path, base, ["friction.mu", "contact.stiffness_n_m", "tube.inner_diameter_m"],
                                       parse_bounds(["friction.mu=0.1,0.6"]))
    assert mu.bounds == Bounds(0.1, 0.6) and stiffness.bounds == Bounds(1e4, 1e7, log=True)
    assert diameter.bounds.low == pytest.approx(0.505e-3) and diameter.bounds.high == pytest.approx(4.95e-3)
    assert stiffness.value(stiffness.unit(3e4)) == pytest.approx(3e4) and stiffness.value(0.5) == pytest.approx(10**5.5)
    assert mu.value(0.5) == pytest.approx(0.35)


@pytest.mark.parametrize("keys, bounds, message", [
    (["friction.muu"], [], "--fit friction.muu: unknown key"),
    (["friction.muu"], ["friction.muu=0,1"], "unknown key friction.muu (allowed here: "
     "friction_blend_m, model, mu, regularisation_s_m)"),
    (["friction.regularisation_s_m"], [], "--fit friction.regularisation_s_m has no default bounds; give them: "
                                          "--bounds friction.regularisation_s_m=LO,HI"),
    (["friction.mu"], ["friction.mu=0.5,0.5"], "--bounds 'friction.mu=0.5,0.5': LO = 0.5 must be below HI = 0.5"),
    (["friction.mu"], ["friction.mu=0.1"], "must look like KEY=LO,HI"),
    (["friction.mu"], ["contact.stiffness_n_m=1,2"], "--bounds contact.stiffness_n_m: not one of the keys to fit"),
    (["contact.stiffness_n_m"], ["contact.stiffness_n_m=0,1e6"], "log scale: LO must be above 0"),
    (["friction.mu"], ["friction.mu=0,11"], "friction.mu = 11 is out of range: allowed [0, 10]"),
    (["friction.mu", "friction.mu"], [], "--fit friction.mu is given twice"),
])
def test_keys_and_bounds_that_cannot_be_fitted_are_refused_naming_them(base, keys, bounds, message):
    with pytest.raises(IdentifyError) as refused:
        fit_keys(resolve_config(BASE), base, keys, parse_bounds(bounds))
    assert message in str(refused.value)


@pytest.mark.parametrize("name, text, message", [
    ("no_outputs.csv", "time_s,insertion_m\n0,1\n1,1\n2,1\n", "has no column one of drive_force_n, tip_travel_m"),
    ("notes.txt", "time_s,insertion_m,drive_force_n\n", "MEASURED must be an .mcap recording or a .csv file, not '.txt'"),
    ("absent.csv", None, "no such file"),
])
def test_the_command_refuses_a_bad_measured_in_one_line_with_exit_2(tmp_path, capsys, name, text, message):
    measured = tmp_path / name
    if text is not None:
        measured.write_text(text)
    code = main(["identify", str(measured), "--config", BASE, "--fit", "friction.mu", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err and str(measured) in err
    assert not (tmp_path / "out").exists()


def test_a_recording_without_joint_states_is_refused_naming_them(tmp_path, bags, base):
    from flex_instrument_sim.bag.plant_recorder import write_paper_recording

    write_paper_recording(tmp_path / "plant.mcap", seconds=0.02)
    bags.copy_recording(tmp_path / "plant.mcap", tmp_path / "renamed.mcap",
                        rename=lambda topic: "/positions" if topic == "/joint_states" else topic)
    assert load_measured(tmp_path / "plant.mcap", base.tube).tip_travel_m is not None
    with pytest.raises(MeasuredError, match=r"renamed.mcap: no joint_states \(sensor_msgs/msg/JointState"):
        load_measured(tmp_path / "renamed.mcap", base.tube)
