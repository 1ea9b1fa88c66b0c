"""Known answers of the dynamic spatial model (physics/spatial/model.py; MODEL.md §8 and §9).

Each test states its tolerance: torsion of a straight wire (M L / (G J)), the order in time of the
Lie-group generalised-alpha step, an elastica bent out of the XY plane (static and settled by the
dynamics), the planar reduction (the packed paper cases against the planar model), the capstan law
in an arc bending toward +Z, and the torque to spin a tensioned wire lying in an arc.
"""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import pytest

from flex_instrument_sim.analysis.run_outputs import summarise
from flex_instrument_sim.core.config import DEFAULT_SCENARIO, load_scenario, merge, packaged_config_dir
from flex_instrument_sim.core.simulation import run_scenario
from flex_instrument_sim.physics import (
    PAPER_MATERIALS, Arc, ContactLaw, DriveSetpoint, FrictionLaw, FrictionModel, InitialShape, InitialState, Instrument,
    Line, SolverSettings, Tube, WireSection,
)
from flex_instrument_sim.physics.drive import DriveMode, RotationSetpoint
from flex_instrument_sim.physics.spatial import SpatialCantilever, SpatialTipLoad
from flex_instrument_sim.physics.spatial.element import DOFS_PER_NODE, SpatialDof
from flex_instrument_sim.physics.spatial.kernels import Row, StepSetting
from flex_instrument_sim.physics.model import StepFailure
from flex_instrument_sim.physics.spatial.model import SpatialInstrumentInTube

STEEL = WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.5e-3)
PAPER_WALL = ContactLaw(1e6, 10.0)


def _coulomb(mu: float, regularisation_s_m: float = 1e4) -> FrictionLaw:
    return FrictionLaw(FrictionModel.COULOMB, mu, mu, 1.0, regularisation_s_m)


def _free(n_elements: int, length_m: float, **kwargs) -> SpatialInstrumentInTube:
    """A steel wire in free space, clamped at the drive (node 0), straight along X."""
    kwargs.setdefault("material_damping_s", 0.0)
    return SpatialInstrumentInTube(Instrument(length_m, n_elements, STEEL), None, PAPER_WALL, _coulomb(0.0), **kwargs)


# -- torsion -------------------------------------------------------------------------------------


def test_torsion_of_a_straight_wire_under_a_tip_moment():
    """MODEL.md §9: L = 0.5 m, M = 1e-4 N m twists the tip by M L / (G J) = 0.106 rad (exact for any
    number of elements: within 1e-9)."""
    model = _free(10, 0.5, tip_load=SpatialTipLoad(moment_nm=(1e-4, 0.0, 0.0)))
    model.solve_static()
    expected = 1e-4 * 0.5 / model.section.torsional_stiffness_nm2
    assert expected == pytest.approx(0.106, rel=0.01)
    assert model.output().tip_rotation_rad == pytest.approx(expected, rel=1e-9)
    # and the drive holds the moment
    assert model.drive_torque_nm == pytest.approx(-1e-4, rel=1e-9)


def test_torsion_between_a_torque_driven_drive_and_a_tip_moment():
    """The drive free about X under a torque M, the tip under -M: the wire, settled dynamically
    (material damping 0.01 s overdamps its torsion), twists by M L / (G J) between its ends,
    within 1e-3."""
    model = _free(10, 0.5, tip_load=SpatialTipLoad(moment_nm=(-1e-4, 0.0, 0.0)), material_damping_s=1e-2,
                  solver=SolverSettings(spectral_radius=0.0))
    for _ in range(400):
        model.step(DriveSetpoint(DriveMode.POSITION, 0.0, RotationSetpoint.torque(1e-4)))
    out = model.output()
    twist = out.drive_rotation_rad - out.tip_rotation_rad
    assert twist == pytest.approx(1e-4 * 0.5 / model.section.torsional_stiffness_nm2, rel=1e-3)


# -- order in time -------------------------------------------------------------------------------


def _vibration_tip(dt_s: float, duration_s: float = 0.4, sample_s: float = 4e-3) -> np.ndarray:
    """Tip positions (every sample_s) after a suddenly applied skew tip force on a straight
    cantilever (4 elements) at rest, the start's accelerations consistent (F/m at the tip);
    undamped, rho_inf = 0.5."""
    force = np.array([0.0, 1e-3, 2e-3])
    model = _free(4, 0.5, tip_load=SpatialTipLoad(force_n=tuple(force)),
                  solver=SolverSettings(time_step_s=dt_s, spectral_radius=0.5))
    tip = DOFS_PER_NODE * (model.n_nodes - 1) + SpatialDof.X
    start = force / model._dofs[Row.MASS, tip : tip + 3]
    model.a[tip : tip + 3] = model._dofs[Row.ABAR, tip : tip + 3] = start
    every, samples = round(sample_s / dt_s), []
    for k in range(1, round(duration_s / dt_s) + 1):
        model.step(DriveSetpoint.position(0.0))
        if k % every == 0:
            samples.append(model.positions_m[-1].copy())
    return np.array(samples)


def test_generalised_alpha_is_second_order_in_time():
    """Halving dt (2, 1, 0.5 ms) divides the RMS error of the tip's path over 0.4 s (against
    dt = 1/16 ms) by 4: each ratio within 3.5 .. 4.5."""
    reference = _vibration_tip(2e-3 / 32)
    errors = [np.sqrt(np.mean((_vibration_tip(dt) - reference) ** 2)) for dt in (2e-3, 1e-3, 0.5e-3)]
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(3.5 < r < 4.5 for r in ratios), (errors, ratios)


# -- elastica out of the plane ---------------------------------------------------------------------


ELASTICA_2 = (0.16064, 0.49346, 0.78175)  #: MODEL.md §8, alpha = P L^2 / EI = 2: u/L, w/L, tip angle


def _elastica_load(length_m: float) -> SpatialTipLoad:
    return SpatialTipLoad(force_n=(0.0, 0.0, 2.0 * STEEL.bending_stiffness_nm2 / length_m**2))


def _check_elastica(positions: np.ndarray, tip_frame: np.ndarray, length_m: float, rel: float) -> None:
    u = (positions[-1, 0] - positions[0, 0] - length_m) / length_m
    w = positions[-1, 2] / length_m
    angle = math.atan2(tip_frame[2, 0], tip_frame[0, 0])
    assert -u == pytest.approx(ELASTICA_2[0], rel=rel)
    assert w == pytest.approx(ELASTICA_2[1], rel=rel)
    assert angle == pytest.approx(ELASTICA_2[2], rel=rel)
    assert np.abs(positions[:, 1]).max() < 1e-12  # it stays in the XZ plane


def test_elastica_bent_toward_z_static_and_against_the_cantilever_solver():
    """A dead tip force along +Z with alpha = 2, 20 elements: within 0.5 % of the elastica, and the
    dynamic model's equilibrium equals the static cantilever solver's to 1e-9 m."""
    length = 0.5
    model = _free(20, length, tip_load=_elastica_load(length))
    model.solve_static(load_steps=4)
    _check_elastica(model.positions_m, model.node_frames()[-1], length, 0.005)
    cantilever = SpatialCantilever(length, 20, model.section, _elastica_load(length))
    cantilever.solve_static(load_steps=4)
    assert np.abs(cantilever.positions_m - model.positions_m).max() < 1e-9


def test_elastica_bent_toward_z_settled_by_the_dynamics():
    """The same load applied at t = 0 and the wire left to settle (material damping 0.1 s): after
    6 s the tip is within 0.5 % of the elastica."""
    length = 0.5
    model = _free(20, length, tip_load=_elastica_load(length), material_damping_s=0.1,
                  solver=SolverSettings(time_step_s=2e-3, spectral_radius=0.0))
    for _ in range(3000):
        model.step(DriveSetpoint.position(0.0))
    _check_elastica(model.positions_m, model.node_frames()[-1], length, 0.005)


# -- planar reduction ------------------------------------------------------------------------------


#: The packaged paper cases (every packaged scenario but the spatial model's own examples).
PAPER_CASES = sorted(path.name for path in packaged_config_dir().glob("*.yaml") if not path.name.startswith("spatial_"))
#: Chaotic under the fine sine: the planar model's own backlash moves 1.8 % when the wall
#: stiffness changes by 1e-9 (relative), and the spatial model's peak wall force lands anywhere
#: from 23 % below to 10 % above the planar's (wall stiffness 1e6 N/m and 1e6 (1 +- 1e-9) N/m),
#: or within 0.2 % of it after a change of the Jacobian's round-off: whether this case passes
#: the 2 % check is chance, so it is not checked (an xfail of it, strict or not, proves nothing).
CHAOTIC = {"fine_nylon_mu05.yaml"}


def _settled(data: dict) -> dict:
    """Overrides that start a fine-manipulation case settled on the centre line at its full
    insertion and run two cycles of its sine, recorded every step (the 101 s insertion before it
    is the insertion cases' own)."""
    profile = data["drive"]["profile"]
    inserted_m = sum(phase["insertion"]["distance_m"] for phase in profile if "insertion" in phase)
    (sine,) = [phase["sine"] for phase in profile if "sine" in phase]
    return {"initial": {"shape": "centre_line", "insertion_m": inserted_m or data["initial"]["insertion_m"]},
            "drive": {"profile": [{"sine": {**sine, "cycles": 2}}]}, "output": {"every_n_steps": 1}}


@pytest.mark.parametrize("case", [c for c in PAPER_CASES if c not in CHAOTIC])
def test_planar_reduction_of_each_paper_case(case):
    """Each packaged paper case with instrument.model: spatial: peak drive force, peak wall force
    and (under a sine) backlash within 2 % of the planar model's. Insertion cases run as packaged;
    fine-manipulation cases from the settled start (`_settled`). In a planar tube the two models
    differ in one term: the spatial model's friction acts on the contact point's velocity, which
    includes r_o times the wire's rotation rate (the planar model, as the paper, uses the node's)."""
    planar = load_scenario(case)
    overrides = _settled(planar.data) if any("sine" in phase for phase in planar.data["drive"]["profile"]) else {}
    planar = load_scenario(case, overrides)
    spatial = load_scenario(case, merge(overrides, {"instrument": {"model": "spatial"}}))
    results = [summarise(scenario, run_scenario(scenario)) for scenario in (planar, spatial)]
    for key in ("peak_drive_force_n", "peak_wall_force_n", "backlash_m"):
        if key in results[0]:
            assert results[1][key] == pytest.approx(results[0][key], rel=0.02), key
    assert results[0]["peak_drive_force_n"] > 1e-3   # forces to compare: the wire pushes on the wall


# -- the capstan bending toward +Z -----------------------------------------------------------------


@pytest.mark.parametrize("mu, ratio", [(0.2, 1.3691), (0.5, 2.1933), (1.0, 4.8105)])
def test_capstan_in_an_arc_bending_toward_z(mu, ratio, mean_pull_n):
    """The planar capstan check (test_paper_checks) in an arc with plane_deg 90: a nylon wire pulled
    slowly back around 90 deg against a tip load T_out along the exit tangent (+Z): pulling force /
    T_out = exp(mu theta) within 2 %."""
    nylon = WireSection.round_wire(PAPER_MATERIALS["nylon"], 0.5e-3)
    entry_m, radius_m, exit_m = 0.5, 0.1, 0.05
    tube = Tube([Line(entry_m), Arc(radius_m, math.pi / 2, math.pi / 2), Line(0.2)], 2e-3, 2.5e-3)
    tension = 1.0
    model = SpatialInstrumentInTube(
        Instrument(0.75, 150, nylon), tube, PAPER_WALL, _coulomb(mu, 1e4),
        tip_load=SpatialTipLoad(force_n=(0.0, 0.0, tension)),
        initial=InitialState(InitialShape.CENTRE_LINE, entry_m + radius_m * math.pi / 2 + exit_m),
        material_damping_s=1e-4)
    print("capstan", mu, mean_pull_n(model) / tension, ratio)
    assert mean_pull_n(model) / tension == pytest.approx(ratio, rel=0.02)


# -- spinning a tensioned wire in an arc -----------------------------------------------------------


def test_torque_to_spin_a_tensioned_wire_lying_in_an_arc():
    """MODEL.md §9: T = 2 N, theta = pi, mu = 0.3, d = 0.5 mm: the drive's torque while the wire
    spins steadily is mu T theta r_o / sqrt(1 + mu^2) = 4.51e-4 N m, within 5 % (the wire, settled
    without friction against the inner wall, then turned at 10 rad/s; torque averaged over the last
    0.1 s of 0.5 s)."""
    mu, tension, radius_m = 0.3, 2.0, 0.25
    tube = Tube([Line(0.1), Arc(radius_m, math.pi), Line(0.1)], 2e-3, 2.5e-3)
    length = 0.1 + radius_m * math.pi + 0.05
    model = SpatialInstrumentInTube(
        Instrument(length, 80, STEEL), tube, PAPER_WALL, _coulomb(0.0),
        tip_load=SpatialTipLoad(force_n=(-tension, 0.0, 0.0)),  # the exit tangent of a half turn is -X
        initial=InitialState(InitialShape.CENTRE_LINE, length), material_damping_s=1e-4)
    model.solve_static(load_steps=4)
    model.set_friction(_coulomb(mu))
    expected = mu * tension * math.pi * STEEL.radius_m / math.sqrt(1 + mu * mu)
    assert expected == pytest.approx(4.51e-4, rel=0.01)
    torques = []
    for k in range(500):
        model.step(DriveSetpoint(DriveMode.POSITION, model.insertion_m, RotationSetpoint.velocity(10.0)))
        if k >= 400:
            torques.append(model.drive_torque_nm)
    print("spin torque", np.mean(torques), expected)
    assert np.mean(torques) == pytest.approx(expected, rel=0.05)


# -- substeps ---------------------------------------------------------------------------------------


def _bench_case(seconds: float):
    """bench's spatial case (the default scenario, 10 elements, mu = 0.5) inserted for `seconds`,
    and the setpoints of the steps from there."""
    scenario = load_scenario(DEFAULT_SCENARIO, {"instrument": {"elements": 10, "model": "spatial"}, "friction": {"mu": 0.5}})
    model, dt = scenario.build_model(), scenario.solver.time_step_s
    steps = round(seconds / dt)
    for k in range(1, steps + 1):
        model.step(scenario.drive.setpoint(k * dt), dt)
    return model, (scenario.drive.setpoint(k * dt) for k in itertools.count(steps + 1))


def test_a_step_with_the_kept_jacobian_lands_where_a_fresh_newton_step_does():
    """Modified Newton across steps (kernels.newton_solve), in bench's case with the tip in the
    bend (25 s): each of 60 steps from the kept factorization ends within 1e-12 m and 1e-12
    (quaternion components) of the same step solved from the same state with a fresh Jacobian (both
    meet the residual tolerances), and most take the kept Jacobian's one update alone."""
    model, setpoints = _bench_case(25.0)
    kept_only = 0
    for setpoint in itertools.islice(setpoints, 60):
        fresh = copy.deepcopy(model)
        fresh._step[StepSetting.FACTOR_H] = 0.0
        fresh.step(setpoint)
        kept = model._step[StepSetting.FACTOR_H] != 0.0
        model.step(setpoint)
        assert np.max(np.abs(model.positions_m - fresh.positions_m)) < 1e-12
        assert np.max(np.abs(model.orientations - fresh.orientations)) < 1e-12
        kept_only += kept and model.newton_iterations == 1  # a kept update that does not converge makes two
    assert kept_only >= 40


def test_after_reset_a_model_steps_as_a_new_one_bit_for_bit():
    """reset() drops the kept Jacobian: the steps after it are those of a model just made."""
    used, _ = _bench_case(0.3)
    used.reset()
    new, _ = _bench_case(0.0)
    for model in (used, new):
        setpoints = _bench_case(0.0)[1]
        for setpoint in itertools.islice(setpoints, 300):
            model.step(setpoint)
    np.testing.assert_array_equal(used.positions_m, new.positions_m)
    np.testing.assert_array_equal(used.orientations, new.orientations)
    np.testing.assert_array_equal(used.v, new.v)


def test_a_step_that_does_not_converge_is_retried_in_substeps_and_never_accepted():
    """As the planar model: a 2 mm jump with a quarter turn in one millisecond converges only in
    halved substeps, reaching both targets at the end of the step; with no halving allowed it
    raises StepFailure and leaves the state and time as they were."""
    tube = Tube([Line(0.1), Arc(0.5, -math.pi / 2, math.pi / 2), Line(0.3)], 2e-3, 2.5e-3)

    def model(**solver) -> SpatialInstrumentInTube:
        return SpatialInstrumentInTube(Instrument(1.0, 10, STEEL), tube, PAPER_WALL, _coulomb(0.5, 1e3),
                                       solver=SolverSettings(**solver),
                                       initial=InitialState(InitialShape.CENTRE_LINE, 0.5))

    jump = DriveSetpoint(DriveMode.POSITION, 0.502, RotationSetpoint.position(math.pi / 2))
    strict = model(max_iterations=6)
    strict.step(jump, 1e-3)
    assert strict.output().substeps > 1
    assert strict.insertion_m == pytest.approx(0.502)
    assert strict.rotation_rad == pytest.approx(math.pi / 2)
    assert strict.time_s == pytest.approx(1e-3)

    hopeless = model(max_iterations=1, max_substep_halvings=0)
    before = hopeless.positions_m.copy(), hopeless.orientations.copy()
    with pytest.raises(StepFailure):
        hopeless.step(jump, 1e-3)
    np.testing.assert_array_equal(hopeless.positions_m, before[0])
    np.testing.assert_array_equal(hopeless.orientations, before[1])
    assert hopeless.time_s == 0.0


# -- through simulate --------------------------------------------------------------------------------


def test_a_spatial_scenario_runs_through_run_scenario_with_its_rotation_columns():
    """spatial_arc_rotation_mu05 shortened to one 90 deg, 0.5 Hz rotation sine in a straight tube
    without friction: the time series has the spatial columns, the drive's rotation is the profile's
    (1e-9 rad), the tip follows it (the twist that spins the wire's own inertia: below 1e-4 rad)
    and stays at z = 0 (1e-9 m)."""
    scenario = load_scenario("spatial_arc_rotation_mu05.yaml", {
        "tube": {"segments": [{"line": {"length_m": 1.5}}]}, "friction": {"mu": 0.0},
        "initial": {"shape": "centre_line", "insertion_m": 1.0},
        "drive": {"profile": [{"rotation_sine": {"amplitude_deg": 90, "frequency_hz": 0.5, "cycles": 1}}]},
        "output": {"every_n_steps": 10},
    })
    series = run_scenario(scenario)
    expected = np.array([scenario.drive.setpoint(t).rotation.value for t in series["time_s"]])
    assert np.abs(series["drive_rotation_rad"] - expected).max() < 1e-9
    assert np.abs(series["drive_rotation_rad"]).max() == pytest.approx(math.pi / 2, rel=1e-6)
    assert np.abs(series["tip_rotation_rad"] - series["drive_rotation_rad"]).max() < 1e-4
    assert np.abs(series["tip_z_m"]).max() < 1e-9
    assert np.isfinite(series["drive_torque_nm"]).all()
