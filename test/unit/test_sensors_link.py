"""The sensor and link models against known answers: losses in their binomial interval, burst
lengths 1/exit, noise std in its chi-square interval, quantized multiples, bias, drift variance
linear in time, the same seed the same draws."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from flex_instrument_sim.core.config import BurstLoss, LinkDirection, SensorSpec, Sensors, WrenchSensor
from flex_instrument_sim.core.link import (CommandLink, DelayLine, LinkChannel, OutputLine, gilbert_elliott,
                                           random_stream)
from flex_instrument_sim.core.sensors import Part, QuantitySensor, SensorSuite, VectorLayout

PERIOD_S = 0.01
N = 4000  # draws: at least 2000 messages for every statistical check


def _suite(sensors: Sensors, width: int = 1, orientation: bool = False) -> SensorSuite:
    layout = VectorLayout(width + 4 * orientation, (Part("joint_position", tuple(range(width)), tuple(range(width))),),
                          width if orientation else None)
    widths = {"joint_position": width, "tip_orientation": 3} if orientation else {"joint_position": width}
    return SensorSuite(sensors, widths, [layout], PERIOD_S)


def _measured(suite: SensorSuite, true: np.ndarray, periods: int = N) -> np.ndarray:
    rows = []
    for _ in range(periods):
        suite.advance()
        rows.append(suite.measure([true])[0])
    return np.array(rows)


def _binomial_interval(n: int, p: float) -> tuple[float, float]:
    return stats.binom.interval(0.999, n, p)


@pytest.mark.parametrize("loss", [0.02, 0.1, 0.5])
def test_share_lost_lies_in_its_binomial_interval(loss):
    channel = LinkChannel(LinkDirection(loss=loss), 3, random_stream(1, "outputs"))
    lost = np.array([channel.draw()[1].copy() for _ in range(N)])
    low, high = _binomial_interval(N, loss)
    for column in lost.T:  # each stream on its own
        assert low <= column.sum() <= high
    assert channel.messages == 3 * N and channel.lost == lost.sum()


def test_burst_lengths_average_one_over_exit():
    enter, exit_ = 0.02, 0.25
    channel = LinkChannel(LinkDirection(burst_loss=BurstLoss(enter, exit_)), 1, random_stream(2, "commands"))
    lost = np.array([channel.draw()[1][0] for _ in range(20 * N)])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    lengths = edges[1::2] - edges[::2]
    assert len(lengths) > 500
    # geometric lengths: mean 1/exit, std sqrt(1 - exit)/exit; 99.9 % normal interval of the mean
    half_width = 3.29 * math.sqrt(1.0 - exit_) / exit_ / math.sqrt(len(lengths))
    assert abs(lengths.mean() - 1.0 / exit_) < half_width


@pytest.mark.parametrize("enter, leave", [(0.01, 0.5), (0.3, 0.2), (0.9, 0.95), (0.5, 0.5)])
def test_the_burst_channel_is_the_chain_step_by_step(enter, leave):
    """gilbert_elliott against the chain walked one draw at a time in Python (the states exactly equal)."""
    rng = np.random.default_rng(3)
    changes, bad = rng.random((300, 6)), rng.random(6) < 0.5
    state, expected = bad.tolist(), []
    for row in changes.tolist():
        state = [change >= leave if was else change < enter for was, change in zip(state, row)]
        expected.append(state)
    assert np.array_equal(gilbert_elliott(changes, bad, enter, leave), expected)


def test_delay_and_jitter_never_below_zero_and_no_overtaking():
    channel = LinkChannel(LinkDirection(delay_s=0.001, jitter_s=0.002), 1, random_stream(3, "commands"))
    delays = np.array([channel.draw()[0][0] for _ in range(N)])
    assert delays.min() == 0.0 and (delays == 0.0).mean() > 0.2  # N(1, 2) ms: 31 % below 0, clipped
    line = DelayLine(1)
    due = [line.put(0.001 * k + d, 0, k) for k, d in enumerate(delays)]
    assert np.all(np.diff(due) >= 0.0)
    assert line.take(10.0, 0.001) == list(range(N))  # in the order sent
    reordered = DelayLine(1, reorder=True)
    for k, d in enumerate(delays):
        reordered.put(0.001 * k + d, 0, k)
    taken = reordered.take(10.0, 0.001)
    assert sorted(taken) == list(range(N)) and taken != list(range(N))


def test_a_lost_message_still_holds_back_the_next_on_its_stream():
    """Without reorder a message waits for the one drawn before it on its stream, even a lost one
    (or, for an output, one not built), so that every due time follows from the draws alone."""
    line = DelayLine(2)
    assert line.put(0.05, 0, "lost", lost=True) is None and len(line) == 0
    assert line.put(0.02, 0, "next") == 0.05  # held back by the lost one
    assert line.put(0.01, 1, "other stream") == 0.01
    assert line.take(1.0, 0.001) == ["other stream", "next"]
    # the output line: two streams, periods at 0 and 10 ms; stream 0's first message lost, stream 1's not built
    outputs = OutputLine(2, [1])
    latencies_s, wanted = np.zeros(2), np.array([True, True])
    delays_s = np.array([[0.05, 0.04], [0.0, 0.0]])
    lost = np.array([[True, False], [False, False]])
    assert outputs.put(0.0, latencies_s, delays_s, lost, 0, np.array([True, False]), "first") == 0
    assert outputs.next_due_s == math.inf and len(outputs) == 0  # nothing of it in flight
    assert outputs.put(0.01, latencies_s, delays_s, lost, 1, wanted, "second") == 1
    assert outputs.next_due_s == 0.04 and len(outputs) == 2  # both held back to their stream's last due time

    def take(line: OutputLine, now_s: float) -> tuple[list[int], ...]:
        """(slots, streams) due by now_s at 1 ms steps."""
        return tuple(list(taken) for taken in line.take(now_s, 0.001))

    assert take(outputs, 0.0389) == ([], []) and outputs.next_due_s == 0.04
    assert take(outputs, 0.04) == ([1], [1]) and outputs.next_due_s == 0.05  # slot 1, stream 1
    assert take(outputs, 0.05) == ([1], [0])
    assert outputs.items[1] == "second" and outputs.next_due_s == math.inf and len(outputs) == 0
    reordered = OutputLine(2, [1], reorder=True)
    reordered.put(0.0, latencies_s, delays_s, lost, 0, wanted, "first")
    reordered.put(0.01, latencies_s, delays_s, lost, 1, wanted, "second")
    assert take(reordered, 0.02) == ([1, 1], [0, 1]) and take(reordered, 0.04) == ([0], [1])  # overtaken


def test_the_output_line_gives_what_a_heap_gives_and_grows_only_with_what_is_in_flight():
    """The array line against DelayLine (a heap) over 3000 periods of 5 streams with jitter, loss,
    latencies and messages not built: the same messages at the same steps in the same order; the
    ring grows to hold a 0.7 s delay at 100 Hz and no further when nothing is in flight."""
    rng = np.random.default_rng(11)
    streams, periods, step_s = 5, 3000, 0.001
    latencies_s = np.array([0.0, 0.002, 0.03, 0.0, 0.0])
    delays_s = np.maximum(0.02 + 0.01 * rng.standard_normal((periods, streams)), 0.0)
    delays_s[1000:1100] += 0.7  # a long delay for a while: 80 periods in flight and more
    lost, wanted = rng.random((periods, streams)) < 0.1, rng.random((periods, streams)) < 0.8
    for reorder in (False, True):
        line, heap = OutputLine(streams, [1], reorder), DelayLine(streams, reorder)
        arrays, heaped = [], []
        for k in range(periods + 1000):
            now_s = round(k * step_s * 10, 9)  # one period of 10 ms a step, here
            if k < periods:
                slot = line.put(now_s, latencies_s, delays_s, lost, k, wanted[k], k)
                line.rows[slot][0] = k
                for i in range(streams):
                    heap.put(now_s + latencies_s[i] + delays_s[k, i], i, (k, i), lost[k, i] or not wanted[k, i])
            arrays += [(k, line.items[slot], stream, line.parts[slot][0][0])
                       for slot, stream in zip(*line.take(now_s, step_s))]
            heaped += [(k, period, stream, period) for period, stream in heap.take(now_s, step_s)]
        assert len(arrays) == np.count_nonzero(~lost & wanted) and arrays == heaped
        assert len(line.items) == 128 and len(line) == 0
    idle = OutputLine(streams, [1])
    for k in range(1000):
        idle.put(0.01 * k, latencies_s, delays_s, lost, k % periods, np.zeros(streams, dtype=bool), k)
    assert len(idle.items) == 64 and idle.next_due_s == math.inf


def test_a_command_arrives_at_the_first_step_at_or_after_its_delay():
    link = CommandLink(LinkDirection(delay_s=0.05), seed=0)
    assert link.send(0.2, "v") == pytest.approx(0.25)
    step = 0.001
    arrivals = [t for t in np.arange(0.2, 0.3, step) if link.arrived(round(t, 6), step)]
    assert arrivals == [pytest.approx(0.25)]


def test_runtime_change_of_delay_and_loss_applies_from_the_next_draw():
    channel = LinkChannel(LinkDirection(delay_s=0.01), 1, random_stream(4, "outputs"))
    assert channel.draw()[0][0] == 0.01
    channel.set(delay_s=0.03, loss=1.0)
    delays, lost = channel.draw()
    assert delays[0] == 0.03 and lost[0]


@pytest.mark.parametrize("std", [2e-6, 1e-3])
def test_noise_std_lies_in_its_chi_square_interval(std):
    measured = _measured(_suite(Sensors(seed=5, joint_position=SensorSpec(noise_std=std))), np.array([0.3]))
    variance = measured[:, 0].var(ddof=1)
    low, high = stats.chi2.interval(0.999, N - 1)
    assert low <= (N - 1) * variance / std**2 <= high


def test_quantized_values_are_whole_multiples_of_the_step():
    step = 1e-6
    measured = _measured(_suite(Sensors(joint_position=SensorSpec(noise_std=5e-6, quantization=step))),
                         np.array([0.123456789]), 500)[:, 0]
    multiples = measured / step
    assert np.max(np.abs(multiples - np.round(multiples))) < 1e-6
    assert len(np.unique(np.round(multiples))) > 10  # the noise still shows, in steps


def test_range_saturates():
    measured = _measured(_suite(Sensors(joint_position=SensorSpec(noise_std=0.1, range=(-0.05, 0.05)))),
                         np.array([0.0]), 500)[:, 0]
    assert measured.min() == -0.05 and measured.max() == 0.05


def test_a_bias_moves_the_value_by_exactly_itself():
    true = np.array([0.25, -0.5])
    measured = _measured(_suite(Sensors(joint_position=SensorSpec(bias=2e-4)), width=2), true, 10)
    assert np.all(measured == true + 2e-4)


def test_drift_variance_grows_linearly_in_time():
    drift_std = 1e-5  # per sqrt(s)
    walks = 4000  # independent components, each a walk
    sensor = QuantitySensor(SensorSpec(drift_std=drift_std), walks, PERIOD_S, random_stream(6, "joint_effort"))
    sensor.refill()
    first = sensor.offsets.copy()
    sensor.refill()
    offsets = np.concatenate([first, sensor.offsets])  # 512 periods: across two blocks
    assert np.all(offsets[0] == 0.0)  # no drift yet at the first period
    low, high = stats.chi2.interval(0.999, walks)
    for period in (10, 100, 300, 500):
        expected = drift_std**2 * period * PERIOD_S
        assert low <= walks * np.mean(offsets[period] ** 2) / expected <= high


def test_orientation_noise_is_a_small_rotation_of_the_given_std():
    std = 0.002
    suite = _suite(Sensors(seed=9, tip_orientation=SensorSpec(noise_std=std)), orientation=True)
    true = np.array([0.0, 0.0, math.sin(0.3), math.cos(0.3)])  # planar: about Z
    measured = _measured(suite, np.concatenate([[0.1], true]), N)[:, 1:]
    assert np.allclose(np.linalg.norm(measured, axis=1), 1.0, atol=1e-12)
    # the relative rotation true^-1 measured: its vector part is half the small rotation vector
    w = true[3] * measured[:, 3] + true[:3] @ measured[:, :3].T
    angles = 2.0 * np.arccos(np.clip(np.abs(w), -1.0, 1.0))
    # |rotation vector|^2 / std^2 ~ chi-square with 3 degrees of freedom, summed over N draws
    low, high = stats.chi2.interval(0.999, 3 * N)
    assert low <= np.sum(angles**2) / std**2 <= high


def test_the_same_seed_gives_the_same_draws_another_seed_others():
    spec = SensorSpec(noise_std=1e-4, drift_std=1e-5)
    runs = [_measured(_suite(Sensors(seed=seed, joint_position=spec)), np.array([0.1]), 300) for seed in (7, 7, 8)]
    assert np.array_equal(runs[0], runs[1])
    assert not np.any(runs[0] == runs[2])
    links = [LinkChannel(LinkDirection(jitter_s=0.01), 2, random_stream(seed, "outputs")).draw()[0].copy()
             for seed in (7, 7, 8)]
    assert np.array_equal(links[0], links[1]) and not np.array_equal(links[0], links[2])


def test_a_change_of_publish_period_keeps_the_walk_continuous():
    spec = SensorSpec(drift_std=1e-3)
    suite = _suite(Sensors(seed=3, joint_position=spec))
    before = _measured(suite, np.array([0.0]), 20)[:, 0]
    suite.set_period(4 * PERIOD_S)
    after = _measured(suite, np.array([0.0]), 200)[:, 0]
    steps_before, steps_after = np.diff(before), np.diff(after)
    # the first step after the change is still of the old period; then twice the size (sqrt 4)
    assert abs(after[0] - before[-1]) < 5 * 1e-3 * math.sqrt(PERIOD_S)
    ratio = steps_after[1:].std() / steps_before.std()
    assert 1.5 < ratio < 2.7


def test_simulate_measures_its_csv_columns_and_keeps_the_truth_beside(tmp_path):
    from flex_instrument_sim.core.simulation import SCALAR_COLUMNS, TimeSeries, measured_columns
    samples, nodes = 50, 3
    scalars = {c: np.linspace(0.0, 1.0, samples) * (i + 1) for i, c in enumerate(SCALAR_COLUMNS)}
    series = TimeSeries(scalars, np.zeros((samples, nodes, 2)), np.zeros((samples, nodes)), np.zeros((samples, nodes)),
                        np.zeros((samples, nodes, 2)))
    sensors = Sensors(joint_position=SensorSpec(bias=1e-3, latency_s=0.02), joint_effort=SensorSpec(noise_std=1e-4))
    measured = measured_columns(series, sensors, 0.01)
    assert set(measured) == {"insertion_m", "drive_force_x_n"}
    insertion = scalars["insertion_m"]
    # 20 ms late at 10 ms a sample: two samples behind, the first value held; then the bias
    assert np.array_equal(measured["insertion_m"], np.concatenate([[insertion[0]] * 2, insertion[:-2]]) + 1e-3)
    assert 0.0 < np.std(measured["drive_force_x_n"] - scalars["drive_force_x_n"]) < 2e-4
    series.write_csv(tmp_path / "timeseries.csv", measured)
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    table = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    assert header[-2:] == ["true_insertion_m", "true_drive_force_x_n"]
    assert np.array_equal(table[:, header.index("true_insertion_m")], insertion)
    assert np.array_equal(table[:, header.index("insertion_m")], measured["insertion_m"])


def test_each_command_topic_draws_from_its_own_stream_whatever_the_order_across_topics():
    spec = LinkDirection(delay_s=0.01, jitter_s=0.004, loss=0.2)
    first, second = CommandLink(spec, seed=3, topics=2), CommandLink(spec, seed=3, topics=2)
    one = [(first.send(0.001 * k, ("a", k), 0), first.send(0.001 * k, ("b", k), 1)) for k in range(200)]
    other = [(second.send(0.001 * k, ("b", k), 1), second.send(0.001 * k, ("a", k), 0))[::-1] for k in range(200)]
    assert one == other
    assert any(a != b for a, b in one)  # the topics' draws differ


@pytest.mark.parametrize("spatial", [False, True])
def test_each_quantity_measures_its_columns_of_the_ports(spatial):
    """joint_position the positions (both joints' in the spatial model), joint_effort the efforts
    and proximal/wrench's fx with the same draw, wrench the other force and torque components."""
    from flex_instrument_sim.interface.impairments import sensor_layouts
    widths, layouts = sensor_layouts(spatial)
    sensors = Sensors(seed=1, joint_position=SensorSpec(bias=1.0), joint_effort=SensorSpec(noise_std=1.0),
                      wrench=WrenchSensor(force_noise_std=1.0, torque_noise_std=1.0))
    names = ("joint_states", "tip_pose", "proximal_wrench", "tip_wrench")
    suite = SensorSuite(sensors, widths, [layouts[n] for n in names], PERIOD_S)
    suite.advance()
    joints, tip, proximal, tip_wrench = suite.measure([np.zeros(layouts[n].width) for n in names])
    j = 2 if spatial else 1
    assert np.array_equal(joints[:j], [1.0] * j) and np.array_equal(joints[j:2 * j], [0.0] * j)
    assert np.all(joints[2 * j:] != 0.0) and proximal[0] == joints[2 * j]
    assert np.array_equal(tip, np.zeros(7))  # no tip sensor
    assert np.all(proximal[1:] != 0.0) and np.all(tip_wrench != 0.0)
    assert not np.any(np.isin(tip_wrench, proximal))  # the tip's own draws


@pytest.mark.parametrize("spatial", [False, True])
def test_the_crtk_ports_compose_with_the_sensors_and_both_links(spatial):
    """measured_js, measured_cp, measured_cf carry the same measurement as joint_states, tip/pose,
    tip/wrench (one draw; noisy, not the truth); setpoint_js and every CRTK output go through the
    output link, each its own stream; servo_jp, move_jp and state_command through the command link."""
    from flex_instrument_sim.core.config import DEFAULT_SCENARIO, load_scenario
    from flex_instrument_sim.core.plant import Plant
    from flex_instrument_sim.interface.impairments import Impairments
    from flex_instrument_sim.interface.table import port
    model = {"instrument": {"model": "spatial"}} if spatial else {}
    scenario = load_scenario(DEFAULT_SCENARIO, {**model, "sensors": {
        "seed": 4, "joint_position": {"noise_std": 1e-3}, "joint_effort": {"noise_std": 1e-3},
        "tip_position": {"noise_std": 1e-3}, "tip_orientation": {"noise_std": 1e-2},
        "wrench": {"force_noise_std": 1e-3, "torque_noise_std": 1e-3}},
        "link": {"commands": {"delay_s": 0.05}, "outputs": {"delay_s": 0.02, "jitter_s": 0.004}}})
    out = Plant(scenario, 1e-3).output()
    impairments = Impairments(scenario, 1e-3, 0.01)
    impairments.capture(out)
    arrived = impairments.outputs_due(1.0)
    values = {p.name: np.array(v) for p, v, _ in arrived}
    assert len(values) == len(impairments.ports) == len(arrived)  # each port once: nothing lost
    for crtk_name, own in (("measured_js", "joint_states"), ("measured_cp", "tip_pose"), ("measured_cf", "tip_wrench")):
        assert np.array_equal(values[crtk_name], values[own]), crtk_name
        assert not np.allclose(values[own], impairments.ports[[p.name for p in impairments.ports].index(own)].values(out),
                               rtol=0.0, atol=1e-9), own  # measured, not exact
    # the compiled measurement reads the true values as float64 vectors, as every sensed port gives them
    from flex_instrument_sim.interface.impairments import sensor_layouts
    sensed = [p.values(out) for p in impairments.ports if (p.values_of or p.name) in sensor_layouts(spatial)[1]]
    assert len(sensed) == 7 and all(v.dtype == np.float64 and v.ndim == 1 for v in sensed)
    setpoint_js = next(p for p in impairments.ports if p.name == "setpoint_js")
    assert np.array_equal(values["setpoint_js"], setpoint_js.values(out))  # no sensor
    # the output link: each CRTK output its own delay draw (jitter 4 ms: no two equal)
    impairments = Impairments(scenario, 1e-3, 0.01)
    impairments.capture(out)
    due_s = {}
    for step in range(100):
        for p, _, _ in impairments.outputs_due(0.001 * step):
            due_s[p.name] = 0.001 * step
    crtk_outputs = ("measured_js", "setpoint_js", "measured_cp", "measured_cv", "measured_cf")
    assert set(crtk_outputs) <= set(due_s) and all(0.0 < due_s[name] < 0.04 for name in crtk_outputs)
    assert len({due_s[name] for name in crtk_outputs}) > 1
    for name in ("servo_jp", "servo_jv", "servo_jf", "move_jp", "state_command"):
        assert impairments.send(0.1, port(name), b"") == pytest.approx(0.15, abs=1e-12), name
    # a plant without the CRTK topics (crtk_interface false) builds none of them, and its own outputs
    # get the same measurements and delays
    with_crtk, without = Impairments(scenario, 1e-3, 0.01), Impairments(scenario, 1e-3, 0.01)
    without.set_wanted([not p.crtk for p in without.ports])
    for period in range(3):
        later = replace(out, time_s=0.01 * period)
        with_crtk.capture(later)
        without.capture(later)

    def arrivals(impairments_, crtk: bool) -> list:
        return [(step, p.name, list(v), stamp) for step in range(100)
                for p, v, stamp in impairments_.outputs_due(0.001 * step) if p.crtk == crtk]

    own = arrivals(with_crtk, False)
    assert len(own) == 3 * 8 and own == arrivals(without, False) and not arrivals(without, True)


def test_what_arrives_and_when_does_not_depend_on_who_subscribes():
    """Two plants of one seed, a jitter larger than the publish period (so that the order rule acts):
    one builds every message, the other only those of subscribers that come and go; every message
    the second builds reaches it at the same step with the same values and stamp as the first's."""
    from flex_instrument_sim.core.config import DEFAULT_SCENARIO, load_scenario
    from flex_instrument_sim.core.plant import Plant
    from flex_instrument_sim.interface.impairments import Impairments
    scenario = load_scenario(DEFAULT_SCENARIO, {"sensors": {"seed": 2, "joint_effort": {"noise_std": 1e-3},
                                                            "tip_position": {"noise_std": 1e-3, "latency_s": 0.003}},
                                                "link": {"outputs": {"delay_s": 0.02, "jitter_s": 0.02, "loss": 0.2}}})
    out = Plant(scenario, 1e-3).output()
    everyone, some = Impairments(scenario, 1e-3, 0.002), Impairments(scenario, 1e-3, 0.002)
    rng = np.random.default_rng(5)
    arrived: tuple[list, list] = ([], [])
    for step in range(1200):
        now_s = round(0.001 * step, 9)
        if step % 2 == 0 and step < 1000:
            if step % 14 == 0:
                some.set_wanted(rng.random(len(some.ports)) < 0.5)
            later = replace(out, time_s=now_s)
            everyone.capture(later)
            some.capture(later)
        for impairments, messages in zip((everyone, some), arrived):
            messages += [(step, p.name, v.tolist(), stamp_s) for p, v, stamp_s in impairments.outputs_due(now_s)]
    built = {(name, stamp_s) for _, name, _, stamp_s in arrived[1]}
    assert 0.3 * len(arrived[0]) < len(built) < 0.7 * len(arrived[0])
    assert [m for m in arrived[0] if (m[1], m[3]) in built] == arrived[1]
    assert everyone.output_link.lost == some.output_link.lost > 0  # the same draws
