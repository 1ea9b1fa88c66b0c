"""The learning environments: the compiled drive and the batched step against known answers, the
Gymnasium contract (env_checker without warnings), seeding, reward and termination, the batched
environment against single ones, and the frame."""

import math
import pickle
import warnings

import gymnasium
import numba
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import flex_instrument_sim.gym as fgym
from flex_instrument_sim.core.config import load_scenario, nest
from flex_instrument_sim.physics import DriveSetpoint
from flex_instrument_sim.physics.batch import InstrumentBatch, Reading, Reference, follow_velocity, follower_limits

REACH, TRACK = fgym.TASKS
#: A short TimeLimit for the tests that need episodes to end (control periods).
SHORT = 6


def _steps(env, actions):
    """(obs, reward, terminated, truncated) of each action in turn."""
    return [env.step(action)[:4] for action in actions]


def test_follower_ramps_within_accel_and_jerk_to_the_command_exactly_and_stops_at_the_range_end():
    limits, h = follower_limits(0.1, 1.0, 100.0, -0.1, 0.2), 1e-3
    reference, speeds, accels = np.zeros(3), [], []
    for _ in range(300):
        follow_velocity(reference, 0.08, limits, h)
        speeds.append(reference[Reference.V])
        accels.append(reference[Reference.A])
    jerks = np.diff([0.0, *accels]) / h
    assert max(np.abs(accels)) <= 1.0 + 1e-12 and max(np.abs(jerks)) <= 100.0 * (1 + 1e-9)
    assert max(speeds) <= 0.08 + 1e-12  # no overshoot of the command
    assert speeds[-1] == 0.08 and accels[-1] == 0.0  # reached exactly, in about 0.08 / 1 + 1 / 100 s
    assert 0.08 <= next(i for i, v in enumerate(speeds) if v == 0.08) * h <= 0.1
    for _ in range(5000):  # toward the end at 0.2 m: it brakes and holds there
        follow_velocity(reference, 0.1, limits, h)
        assert reference[Reference.X] <= 0.2
    assert reference[Reference.X] > 0.2 - 1e-3 and abs(reference[Reference.V]) < 0.05


@pytest.fixture(scope="module")
def scenario():
    # few Newton iterations: steps must be halved, so that the kernel's halving is compared too
    return load_scenario("fine_bezier_mu05", {"solver": {"max_iterations": 3}})


def _batch_beside_model(scenario, periods: int = 20):
    """Instrument 1 of a batch of two and a model stepped to the same drive positions, 5 steps of
    1 ms a period: yields (batch, model, the model's halved steps in the period) after each period."""
    limits = scenario.limits
    model = scenario.build_model()
    batch = InstrumentBatch(scenario.build_model(), 2, follower_limits(
        limits.max_speed_m_s, limits.max_accel_m_s2, limits.max_jerk_m_s3, limits.min_insertion_m,
        limits.max_insertion_m), 1e-3, 5)
    batch.place(0, 0.45)
    batch.place(1, 0.5)
    model.initial = batch.template.initial  # the same placing: centre line, tip at 0.5 m, settled
    model.reset()
    for period in range(periods):
        commands = np.array([-0.05, 0.1 if period < periods // 2 else -0.1])
        positions = []
        reference = batch.reference[1].copy()
        for _ in range(5):
            follow_velocity(reference, commands[1], batch.limits, 1e-3)
            positions.append(reference[Reference.X])
        batch.advance(commands, np.zeros(2, dtype=np.bool_))
        halved = 0
        for position in positions:
            model.step(DriveSetpoint.position(position), 1e-3)
            halved += model.output().substeps > 1
        assert not batch.failed.any()
        yield batch, model, halved


def test_batched_step_is_the_models_step_under_the_same_drive_positions_halvings_included(scenario):
    halved = 0
    for batch, model, halved_now in _batch_beside_model(scenario):
        halved += halved_now
        # Not bit for bit where halved: the pieces' targets are interpolated in absolute x here, in
        # insertion there (1 ulp apart), and Newton stops elsewhere within its tolerance (1e-9 N).
        state, expected = batch.dofs[1], model.kernel_arrays().dofs
        np.testing.assert_allclose(state[0], expected[0], rtol=0, atol=1e-12)  # coordinates, m and rad
        np.testing.assert_allclose(state[1], expected[1], rtol=0, atol=1e-9)  # velocities
        # accelerations: 1 ulp of x over h^2 is about 1e-10 m/s^2
        np.testing.assert_allclose(state[2:4], expected[2:4], rtol=1e-6, atol=1e-7)
        readings = batch.readings[1]
        assert readings[Reading.DRIVE_FORCE] == pytest.approx(model.drive_axial_force_n, rel=1e-9, abs=1e-12)
        assert readings[Reading.INSERTION] == pytest.approx(model.insertion_m, abs=1e-12)
        assert readings[Reading.DRIVE_VELOCITY] == pytest.approx(model.v[0], abs=1e-9)
        tip = readings[[Reading.TIP_X, Reading.TIP_Y]]
        np.testing.assert_allclose(tip, model.output().tip_position_m[:2], rtol=0, atol=1e-12)
        assert readings[Reading.TIP_TRAVEL] == scenario.tube.arc_lengths(tip[None])[0]
    assert halved > 0


def test_batched_step_is_the_models_through_the_last_resort_of_backtracking(monkeypatch):
    """fine_arc_settled with its arc a bending section at -90 deg, mu = 0.5, straightened at 90
    deg/s in steps of 0.1 ms, the drive held (the batch's template steered: its tube and parameters
    are the batch's): steps that plain Newton cannot converge at any substep take the last resort
    (model.advance_backtracking, counted) in the model and in the kernel alike, and the batch's
    instrument stays the model's within 1e-12 m in every coordinate at every step."""
    from flex_instrument_sim.physics import model as model_module
    scenario = load_scenario("fine_arc_settled", nest("friction.mu", 0.5) | {"tube": {"segments": [
        {"line": {"length_m": 0.1}}, {"bending": {"length_m": 0.25 * math.pi, "angle_deg": -90}},
        {"line": {"length_m": 0.3}}]}})
    last_resorts = []
    real = model_module.advance_backtracking
    monkeypatch.setattr(model_module, "advance_backtracking", lambda *args: last_resorts.append(1) or real(*args))
    limits = scenario.limits
    model = scenario.build_model()
    batch = InstrumentBatch(scenario.build_model(), 1, follower_limits(
        limits.max_speed_m_s, limits.max_accel_m_s2, limits.max_jerk_m_s3, limits.min_insertion_m,
        limits.max_insertion_m), 1e-4, 1)
    batch.place(0, model.insertion_m)
    held, angle, rate = model.insertion_m, -0.5 * math.pi, math.radians(90.0)
    for _ in range(1200):  # the first last resort comes at 73.8 ms, three more by 120 ms
        target = min(angle + rate * 1e-4, math.radians(-60.0))
        for steered in (model, batch.template):
            steered.set_bend(target, (target - angle) / 1e-4)
        angle = target
        model.step(DriveSetpoint.position(held), 1e-4)
        batch.advance(np.zeros(1), np.zeros(1, dtype=np.bool_))
        assert not batch.failed.any()
        np.testing.assert_allclose(batch.dofs[0, 0], model.kernel_arrays().dofs[0], rtol=0, atol=1e-12)
    assert len(last_resorts) > 0


def test_batched_step_takes_the_friction_along_the_tube_bit_for_bit():
    """The first bend's mu 0.8 beside 0.5 elsewhere, no step halved: the batch's state is the
    model's bit for bit, and differs from the uniform tube's (so the batch read the coefficients)."""
    along = load_scenario("fine_bezier_mu05", nest("tube.segments[1].bezier.friction.mu", 0.8))
    assert along.friction.varies_along
    for batch, model, halved in _batch_beside_model(along):
        assert halved == 0
        np.testing.assert_array_equal(batch.dofs[1], model.kernel_arrays().dofs)
    *_, (_, uniform_model, _) = _batch_beside_model(load_scenario("fine_bezier_mu05"))
    assert np.abs(model.kernel_arrays().dofs[0] - uniform_model.kernel_arrays().dofs[0]).max() > 1e-5  # about 0.1 mm apart


@pytest.mark.parametrize("env_id", fgym.TASKS)
def test_each_id_passes_the_env_checker_without_warnings(env_id):
    env = gymnasium.make(f"flex_instrument_sim.gym:{env_id}", render_mode="rgb_array")
    assert env.spec.max_episode_steps == 1000  # 10 s of 10 ms control periods
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (360, 640, 3) and frame.dtype == np.uint8
    blue = np.all(np.abs(frame.astype(int) - (31, 119, 180)) < 8, axis=-1)  # tab:blue, the instrument
    assert blue.sum() > 50


def test_the_same_seed_gives_the_same_episode_bit_for_bit_and_another_seed_another():
    env = gymnasium.make(REACH)
    actions = np.random.default_rng(3).uniform(-1, 1, (8, 1)).astype(np.float32)
    first = (env.reset(seed=7)[0], _steps(env, actions))
    again = (env.reset(seed=7)[0], _steps(env, actions))
    other = (env.reset(seed=8)[0], _steps(env, actions))
    # the command of the last action, scaled in float64 (not rounded to float32 on the way)
    assert env.unwrapped.instruments.batch.command_m_s[0] == float(actions[-1, 0]) * 0.1
    np.testing.assert_array_equal(first[0], again[0])
    for a, b in zip(first[1], again[1]):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:] == b[1:]
    assert not np.array_equal(first[0], other[0])


def test_reach_rewards_minus_the_error_and_the_force_penalty_and_ends_after_0_2_s_within_half_a_mm():
    settings = fgym.TaskSettings(force_limit_n=0.02, force_penalty_per_n=0.5)
    env = gymnasium.make(REACH, settings=settings)
    obs, info = env.reset(seed=2)
    assert obs[fgym.Obs.ERROR] == info["error_m"] == info["target_travel_m"] - info["tip_travel_m"]
    errors, penalised = [], 0
    for _ in range(1000):
        action = np.clip([30.0 * obs[fgym.Obs.ERROR] / 0.1], -1, 1).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        excess = max(abs(info["drive_force_n"]) - 0.02, 0.0)
        penalised += excess > 0
        assert reward == pytest.approx(-abs(info["error_m"]) - 0.5 * excess, abs=1e-15)
        errors.append(abs(info["error_m"]))
        if terminated or truncated:
            break
    assert terminated and not truncated and penalised > 0
    assert max(errors[-20:]) < 0.5e-3 and errors[-21] >= 0.5e-3  # exactly 20 periods of 10 ms inside


def test_track_follows_the_fine_manipulation_sine_and_is_only_truncated():
    env = gymnasium.make(TRACK, max_episode_steps=SHORT)
    _, info = env.reset(seed=0)
    start = info["target_travel_m"]
    for k in range(1, SHORT + 1):
        _, reward, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
        assert info["target_travel_m"] == pytest.approx(start + 0.01 * math.sin(2 * math.pi * 0.01 * k), abs=1e-12)
        assert reward == -abs(info["error_m"]) and not terminated
    assert truncated


def test_batched_env_equals_single_envs_with_the_same_seeds_through_autoreset():
    n, seed = 3, 11
    vector = gymnasium.make_vec(REACH, num_envs=n, vectorization_mode="vector_entry_point", max_episode_steps=SHORT)
    assert vector.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    singles = [gymnasium.make(REACH, max_episode_steps=SHORT) for _ in range(n)]
    obs = vector.reset(seed=seed)[0]
    single_obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_allclose(obs, single_obs, rtol=0, atol=1e-9)
    rng, done, resets = np.random.default_rng(0), np.zeros(n, dtype=bool), 0
    for _ in range(2 * SHORT + 2):
        actions = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        obs, reward, terminated, truncated, _ = vector.step(actions)
        for i, env in enumerate(singles):
            if done[i]:  # next-step autoreset: the vector env resets it in this step
                expected, resets = (env.reset()[0], 0.0, False, False), resets + 1
            else:
                expected = env.step(actions[i])[:4]
            np.testing.assert_allclose(obs[i], expected[0], rtol=0, atol=1e-9)
            assert (reward[i], terminated[i], truncated[i]) == pytest.approx(expected[1:], abs=1e-9)
        done = terminated | truncated
    assert resets == 2 * n


def test_the_batched_step_runs_on_tbb():
    """The threads of the batched step are TBB's (a dependency): work stealing, where numba's OpenMP
    layer splits the instruments into fixed halves that a core held by other work delays."""
    vector = gymnasium.make_vec(REACH, num_envs=2, vectorization_mode="vector_entry_point")
    vector.reset(seed=0)
    vector.step(np.zeros((2, 1), dtype=np.float32))
    assert numba.threading_layer() == "tbb"


def test_bad_arguments_are_refused_in_one_line():
    with pytest.raises(ValueError, match=r"control_period_s = 0.0105 must be a whole number of the scenario's time "
                                         r"steps \(solver.time_step_s = 0.001 s\)"):
        gymnasium.make(REACH, control_period_s=0.0105)
    with pytest.raises(ValueError, match="planar model"):
        gymnasium.make(REACH, scenario="spatial_arc_rotation_mu05")
    env = gymnasium.make(REACH, overrides={"friction.mu": 0.2})
    assert env.unwrapped.instruments.scenario.friction.kinetic_coefficient == 0.2


def test_worked_example_counts_successes_and_times_to_target_as_single_envs_give_them():
    from flex_instrument_sim.apps.gym_example import proportional, run_policy

    result = run_policy("p", proportional(30.0), 3, seed=5)
    times = []
    for i in range(3):  # the same episodes one by one: time of termination less the 0.2 s hold
        env = gymnasium.make(REACH)
        obs, _ = env.reset(seed=5 + i)
        for _ in range(1000):
            obs, _, terminated, truncated, info = env.step(np.clip([30.0 * obs[fgym.Obs.ERROR] / 0.1], -1, 1)
                                                           .astype(np.float32))
            if terminated or truncated:
                break
        assert terminated
        times.append(info["time_s"] - 0.2)
    assert result.success_rate == 1.0 and result.episodes == 3
    assert result.mean_time_to_target_s == pytest.approx(np.mean(times), abs=1e-12)
    assert result.line() == f"policy=p episodes=3 success_rate=1.00 mean_time_to_target_s={np.mean(times):.3f}"


def test_a_start_whose_static_settling_fails_is_moved_on_by_a_tenth_of_a_mm():
    env = gymnasium.make(REACH, settings=fgym.TaskSettings(start_insertion_m=(0.50277, 0.50277)))
    _, info = env.reset(seed=0)
    # 0.50277 m does not settle (a known case of the static solve from the centre line); 0.50287 does
    assert info["insertion_m"] == pytest.approx(0.50287, abs=1e-9)


def test_gym_example_refuses_no_episodes_in_one_line(capsys):
    from flex_instrument_sim.apps.cli import main

    assert main(["gym-example", "--episodes", "0"]) == 2
    assert capsys.readouterr().err == "flex-instrument-sim: --episodes 0: must be at least 1\n"


#: Sensors on the observations: insertion noise, a drive-force bias, a velocity sensor two control
#: periods late (joint_states is one message: its three values come as late) and a noisy tip tracker.
SENSED = {"sensors.joint_position.noise_std": 2e-4, "sensors.joint_effort.bias": 0.05,
          "sensors.joint_velocity.latency_s": 0.02, "sensors.tip_position.noise_std": 1e-4}


def _sensed_run(env, seed, actions):
    """(observations, infos) of a reset with seed and the steps under actions ((periods, n, 1))."""
    obs, info = env.reset(seed=seed)
    observations, infos = [obs], [info]
    for action in actions:
        obs, *_, info = env.step(action)
        observations.append(obs)
        infos.append(info)
    return np.array(observations), infos


def test_sensors_measure_the_observations_seeded_by_reset_and_batched_as_single_envs():
    from scipy.stats import chi2

    n, periods, seed = 3, 70, 21
    actions = np.random.default_rng(4).uniform(-1, 1, (periods, n, 1)).astype(np.float32)
    vector = gymnasium.make_vec(REACH, num_envs=n, vectorization_mode="vector_entry_point", overrides=SENSED)
    measured, infos = _sensed_run(vector, seed, actions)
    true = {key: np.array([info[key] for info in infos]) for key in ("insertion_m", "drive_velocity_m_s",
                                                                     "drive_force_n", "tip_travel_m")}
    Obs = fgym.Obs
    # two periods late, the episode's first value held before
    late = {key: np.concatenate([values[[0, 0]], values[:-2]]) for key, values in true.items()}
    np.testing.assert_array_equal(measured[..., Obs.DRIVE_VELOCITY], late["drive_velocity_m_s"])
    noise = (measured[..., Obs.INSERTION] - late["insertion_m"]).ravel()
    samples = noise.size  # the mean is known (0): the chi-square of samples degrees of freedom
    low, high = chi2.ppf([0.0005, 0.9995], samples) / samples
    assert low < np.mean(noise**2) / 2e-4**2 < high
    np.testing.assert_allclose(measured[..., Obs.DRIVE_FORCE] - late["drive_force_n"], 0.05, rtol=0, atol=1e-12)
    travel_noise = (measured[..., Obs.TIP_TRAVEL] - true["tip_travel_m"]).ravel()
    assert 0.5e-4 < np.std(travel_noise) < 2e-4  # the tracker's noise along the tube (about 1e-4)
    single = gymnasium.make(REACH, overrides=SENSED)
    for i in range(n):  # each instrument as a single environment of seed + i (reset(seed) reseeds it all)
        alone, _ = _sensed_run(single, seed + i, actions[:, i])
        np.testing.assert_allclose(measured[:, i], alone, rtol=0, atol=1e-9)
    again, _ = _sensed_run(vector, seed, actions)
    np.testing.assert_array_equal(again, measured)
    copied = pickle.loads(pickle.dumps(vector))  # a copy goes on as the original, noise included
    np.testing.assert_array_equal(copied.step(actions[0])[0], vector.step(actions[0])[0])
    other, _ = _sensed_run(vector, seed + n, actions)
    assert np.all(other[..., Obs.INSERTION] != measured[..., Obs.INSERTION])


def test_the_gym_bench_times_whole_blocks_of_each_case_in_turn():
    from flex_instrument_sim.apps.gym_bench import BLOCK_ENV_STEPS, env_steps_per_s

    calls = []

    def case(name, num_envs):
        return lambda: (lambda action: calls.append(name), num_envs, lambda rng: None)

    rates = env_steps_per_s({"one": case("one", 1), "many": case("many", 64)}, 0.01)
    timed = calls[6:]  # after 3 warming steps of each
    block = ["one"] * BLOCK_ENV_STEPS + ["many"] * (BLOCK_ENV_STEPS // 64)
    rounds = len(timed) // len(block)
    assert rounds >= 1 and timed == block * rounds
    assert set(rates) == {"one", "many"} and all(fastest >= mean > 0 for fastest, mean in rates.values())
