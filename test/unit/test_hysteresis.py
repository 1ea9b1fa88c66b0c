"""The hysteresis operators and their inverses (flex_instrument_sim.compensation), against known answers."""

import json

import numpy as np
import pytest

from flex_instrument_sim import compensation
from flex_instrument_sim.compensation import Backlash, BoucWen, PrandtlIshlinskii, parameters_dict, play


def _triangle(amplitude: float, step: float, half_cycles: int) -> np.ndarray:
    """0 up to +amplitude, then down and up between -amplitude and +amplitude (exact binary steps)."""
    up = np.arange(0.0, amplitude + step / 2, step)
    down = np.arange(amplitude, -amplitude - step / 2, -step)
    parts = [up] + [(down if i % 2 == 0 else -down)[1:] for i in range(half_cycles)]
    return np.concatenate(parts)


def _random_walk(rng: np.random.Generator, samples: int, start: float = 0.0) -> np.ndarray:
    """A path with many reversals of all sizes (m)."""
    return start + np.cumsum(rng.normal(0.0, 5e-5, samples) * rng.choice([1.0, 10.0], samples, p=[0.95, 0.05]))


def _random_pi(rng: np.random.Generator) -> PrandtlIshlinskii:
    thresholds = np.concatenate([[0.0], np.sort(rng.uniform(1e-4, 5e-3, 7))])
    weights = np.concatenate([[rng.uniform(0.05, 0.5)], rng.uniform(0.0, 0.4, 7)])
    weights[3] = 0.0  # NNLS leaves some weights at zero
    return PrandtlIshlinskii(tuple(thresholds), tuple(weights), rng.uniform(-1e-3, 1e-3))


def test_a_play_operator_on_a_triangle_wave_gives_the_parallelogram_loop():
    amplitude, r = 1.0, 0.25
    x = _triangle(amplitude, 1 / 64, 4)
    z = play(x, [r], [x[0] - r])[:, 0]
    # Rising: the play follows x - r, from the bottom's -A + r on; falling: x + r below the top's A - r.
    expected = np.empty_like(x)
    rising = np.concatenate([[True], np.diff(x) > 0])
    top, bottom = amplitude - r, -amplitude + r
    first_top = int(np.argmax(x))
    expected[: first_top + 1] = x[: first_top + 1] - r
    for k in range(first_top + 1, len(x)):
        expected[k] = max(x[k] - r, bottom) if rising[k] else min(x[k] + r, top)
    np.testing.assert_array_equal(z, expected)
    # The loop: width 2 r at every output level, output stroke 2 (A - r).
    last_cycle = slice(len(x) - 256, len(x))
    assert np.ptp(z[last_cycle]) == 2 * (amplitude - r)
    for level in (-0.5, 0.0, 0.5):
        at_level = x[last_cycle][z[last_cycle] == level]
        assert at_level.max() - at_level.min() == 2 * r


def test_the_backlash_model_is_the_play_with_gain_and_offset():
    x = _triangle(0.01, 1 / 2**12, 2)
    model = Backlash(width_m=0.004, gain=0.9, offset_m=1e-3)
    np.testing.assert_allclose(model.response(x), 0.9 * play(x, [0.002], [x[0] - 0.002])[:, 0] + 1e-3, rtol=0, atol=1e-15)


def test_the_pi_inverse_composed_with_the_pi_operator_is_the_identity():
    rng = np.random.default_rng(7)
    for _ in range(5):
        model = _random_pi(rng)
        inverse = model.inverse()
        x = _random_walk(rng, 3000, start=1.0)
        y = model.response(x)
        np.testing.assert_allclose(inverse.response(y), x, rtol=0, atol=1e-9)
        # and the other way round, through the online compensator
        compensator = model.compensator(reference_input_m=1.0)
        desired = compensator.output_m + _random_walk(rng, 3000)
        commands = np.array([compensator.command(d) for d in desired])
        np.testing.assert_allclose(model.response(np.concatenate([[1.0], commands]))[1:], desired, rtol=0, atol=1e-9)


def test_the_pi_inverse_formula_agrees_with_numeric_inversion():
    """Bisection on the PI operator's one-step map (strictly increasing as w_0 > 0) from its state."""
    rng = np.random.default_rng(11)
    model = _random_pi(rng)
    r, w = np.asarray(model.thresholds_m), np.asarray(model.weights)
    state = model.initial_states_m(0.0)
    compensator = model.compensator(reference_input_m=0.0)
    desired = compensator.output_m + _random_walk(rng, 400)
    for target in desired:
        def output(x, state=state):
            return float(np.dot(w, np.minimum(x + r, np.maximum(x - r, state)))) + model.offset_m
        low, high = -1.0, 1.0
        for _ in range(80):
            middle = 0.5 * (low + high)
            low, high = (middle, high) if output(middle) < target else (low, middle)
        numeric = 0.5 * (low + high)
        assert compensator.command(target) == pytest.approx(numeric, abs=1e-9)
        state = np.minimum(numeric + r, np.maximum(numeric - r, state))


def test_the_backlash_inverse_tracks_exactly_after_the_first_reversal():
    """The plant's play starts pulled back (at x0 + a), the compensator thinks it pushed in (x0 - a):
    the tip lags until the desired motion first reverses, then follows it exactly."""
    model = Backlash(width_m=0.003, gain=0.95, offset_m=2e-4)
    a, x0 = model.half_width_m, 1.0
    compensator = model.compensator(reference_input_m=x0)
    t = np.linspace(0.0, 3.0, 3001)
    desired = compensator.output_m + 0.004 * np.sin(2 * np.pi * t) + 0.001 * np.sin(2 * np.pi * 3.3 * t)
    commands = np.array([compensator.command(d) for d in desired])
    plant = model.gain * play(commands, [a], [x0 + a])[:, 0] + model.offset_m
    error = np.abs(plant - desired)
    first_reversal = int(np.flatnonzero(np.diff(np.sign(np.diff(desired))) != 0)[0]) + 1
    assert error[:first_reversal].max() > 1e-3  # the lag before it is real
    assert error[first_reversal + 1:].max() < 1e-12


def test_the_bouc_wen_inverse_composed_with_the_model_tracks_the_desired_travel():
    rng = np.random.default_rng(3)
    models = [
        BoucWen(1.0, -0.6, 1e-3, saturation_m=1.5e-3, gamma_over_beta=0.2, exponent=1.0),
        BoucWen(0.98, -0.98, 0.0, saturation_m=1.2e-3, gamma_over_beta=1.0, exponent=6.0),  # a dead band
    ]
    for model in models:
        compensator = model.compensator(reference_input_m=1.0)
        desired = compensator.output_m + _random_walk(rng, 800)
        commands = np.array([compensator.command(d) for d in desired])
        np.testing.assert_allclose(model.response(np.concatenate([[1.0], commands]))[1:], desired, rtol=0, atol=1e-9)


def test_a_sharp_bouc_wen_dead_band_is_the_backlash_of_twice_its_saturation():
    x = _triangle(0.01, 1 / 2**14, 3)
    sharp = BoucWen(1.0, -1.0, 0.0, saturation_m=1e-3, gamma_over_beta=1.0, exponent=60.0)
    np.testing.assert_allclose(sharp.response(x), Backlash(2e-3, 1.0, 0.0).response(x), rtol=0, atol=5e-5)


def test_a_bouc_wen_whose_output_can_fall_as_the_input_rises_has_no_inverse():
    with pytest.raises(ValueError, match="hysteretic_gain = -2"):
        BoucWen(1.0, -2.0, 0.0, saturation_m=1e-3, gamma_over_beta=0.5, exponent=2.0).compensator(0.0)


def test_a_pi_operator_without_a_linear_part_has_no_inverse():
    with pytest.raises(ValueError, match=r"weights = \[0.0, 1.0\]"):
        PrandtlIshlinskii((0.0, 1e-3), (0.0, 1.0), 0.0).inverse()


def test_load_gives_the_compensator_of_a_hysteresis_json(tmp_path):
    model = PrandtlIshlinskii((0.0, 1e-3, 2e-3), (0.2, 0.5, 0.3), 1e-4)
    path = tmp_path / "hysteresis.json"
    path.write_text(json.dumps({"model": model.name, "parameters": parameters_dict(model), "reference_input_m": 0.5}))
    loaded = compensation.load(path)
    assert loaded.model == model and loaded.reference_input_m == 0.5
    direct = model.compensator(0.5)
    for desired in (0.4995, 0.501, 0.5003, 0.4999):
        assert loaded.command(desired) == direct.command(desired)
    loaded.reset()
    assert loaded.output_m == pytest.approx(model.response(np.array([0.5]))[0], abs=1e-15)
    with pytest.raises(ValueError, match="desired_m = nan"):
        loaded.command(float("nan"))
    path.write_text(json.dumps({"model": "preisach", "parameters": {}, "reference_input_m": 0.0}))
    with pytest.raises(ValueError, match="'preisach' is not one of backlash, prandtl-ishlinskii, bouc-wen"):
        compensation.load(path)
