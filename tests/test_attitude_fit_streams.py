"""attitude-fit's time offset tau and world gradient G against simulated truth."""

import numpy as np
import pytest

from magbench.bench.testing import SCENARIOS
from magbench.estimators import make_estimator
from magbench.io import scenario
from magbench.io.data import ArrayData, Truth
from magbench.models.kinematics import Streams
from magbench.sim.motion import vehicle
from magbench.sim.sensors import compose
from magbench.sim.simulate import simulate


def test_a_15_ms_attitude_delay_is_recovered_to_1_ms():
    """scenarios/attitude-delay.yaml: recorded attitudes 15 ms late. The fit finds tau within
    1 ms (the issue's bound; measured within 0.03 ms on seeds 1-3), its hard iron is then
    within 10 nT where the fit without tau is ~250 nT off (measured 1.5-5 / 248-270 nT)."""
    scn = scenario.load(SCENARIOS / "attitude-delay.yaml")
    for seed in (1, 2, 3):
        data = simulate(scn, seed)
        assert data.truth.attitude_delay_s == 0.015 and data.truth.attitudes is not None
        with_tau = make_estimator("attitude-fit").fit(data)
        without = make_estimator("attitude-fit", {"time_offset": False}).fit(data)
        assert with_tau.status == "converged"
        assert abs(with_tau.time_offsets[0].tau_s - 0.015) < 1e-3
        err = np.linalg.norm(with_tau.sensors[0].o - data.truth.o[0])
        err_without = np.linalg.norm(without.sensors[0].o - data.truth.o[0])
        assert err < 10 and err_without > 10 * err, (err, err_without)


def _moving_sensor(seed: int, G_world: np.ndarray, tau: float, noise_nT: float = 10.0, n: int = 4000):
    """One sensor turned (vehicle manoeuvre, 100 Hz) and moved (0.3 m sinusoids) through a
    linear field b0 + G (p - p_mean); its attitudes and positions recorded tau late."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0

    def attitude(times):
        return vehicle(times, yaw_turns=2, duration_s=n / 100.0, pitch_deg=40, pitch_period_s=7, roll_deg=25,
                       roll_period_s=5)

    def position(times):  # m, world
        return 0.3 * np.column_stack([np.sin(2 * np.pi * times / T) for T in (9, 13, 17)])

    p = position(t)
    b0 = np.array([0.0, 20_000.0, -43_000.0])
    b = b0 + (p - p.mean(axis=0)) @ G_world.T
    A, o = compose(scale=rng.uniform(-2, 2, 3), soft_iron=rng.uniform(-3, 3, (3, 3)), hard_iron_nT=rng.uniform(
        -500, 500, 3), misalignment_deg=rng.uniform(-2, 2, 3))
    att = attitude(t)
    B = (att.inv().apply(b)) @ A.T + o + noise_nT * rng.standard_normal((n, 3))
    truth = Truth(A[None], o[None], attitudes=att, attitude_delay_s=tau)
    # motion capture: attitudes and positions from one recorder, both tau late
    return ArrayData(B[:, None, :], np.zeros((1, 3)), t, attitude(t - tau), truth, scalar=np.linalg.norm(b, axis=1),
                     trajectory=position(t - tau))


G_TRUE = np.array([[2000.0, 500.0, -300.0], [500.0, -1000.0, 800.0], [-300.0, 800.0, -1000.0]])  # nT/m


@pytest.mark.parametrize("seed", [1, 2])
def test_the_world_gradient_and_tau_are_found_within_their_standard_errors(seed):
    """A sensor moved through a linear field: G's five numbers and tau within 4 of their
    (cluster-robust) standard errors of the truth, and those errors small against G. Over
    seeds 1-8 the errors / SE have RMS 0.92 (40 G entries): the SEs are calibrated."""
    data = _moving_sensor(seed, G_TRUE, tau=-0.012)
    res = make_estimator("attitude-fit", {"field_nT": float(np.hypot(20_000.0, 43_000.0))}).fit(data)  # |b0|
    assert res.status == "converged", res.message
    G = res.world_fields[0].gradient_nT_per_m
    se = res.world_fields[0].gradient_se_nT_per_m
    err = np.array([G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2]]) - np.array([2000, 500, -300, -1000, 800])
    assert np.all(np.abs(err) <= 4 * se), (err, se)
    assert se.max() < 50  # nT/m: the data pin G down (|G| ~ 2000 nT/m)
    tau, tau_se = res.time_offsets[0].tau_s, res.time_offsets[0].se_s
    assert abs(tau + 0.012) <= max(4 * tau_se, 1e-4), (tau, tau_se)
    assert np.allclose(G, G.T) and abs(np.trace(G)) < 1e-9


def test_without_positions_the_model_is_uniform_and_linear_needs_them():
    data = _moving_sensor(3, G_TRUE, tau=0.0)
    from dataclasses import replace

    bare = replace(data, trajectory=None)
    res = make_estimator("attitude-fit").fit(bare)
    assert res.world_fields[0].gradient_nT_per_m is None
    with pytest.raises(ValueError, match="gradient 'linear' needs positions"):
        make_estimator("attitude-fit", {"gradient": "linear"}).fit(bare)


def test_streams_interpolate_and_flag_gaps():
    """Slerp halfway between two samples; a time in a dropped stretch is flagged; the rate is
    the interval's rotation over its length."""
    from scipy.spatial.transform import Rotation

    t = np.array([0.0, 0.1, 0.2, 0.3, 1.0, 1.1])
    att = Rotation.from_rotvec(np.outer(t, [0, 0, 1.0]))  # 1 rad/s about z
    s = Streams(t, att, trajectory=np.outer(t, [2.0, 0, 0])).at(0.05)
    assert np.allclose(s.attitudes.as_rotvec()[:3, 2], t[:3] + 0.05)
    assert np.allclose(s.omega[:3], [0, 0, 1.0]) and np.allclose(s.velocity[:3], [2.0, 0, 0])
    assert s.in_gap.tolist() == [False, False, False, True, False, True]  # 0.35 in the gap; 1.15 past the end


def test_ml_joint_reports_the_attitude_delay_and_keeps_its_minimum():
    """dipole.yaml with the recorded attitudes 50 ms late (half a sample at 10 Hz): ml-joint's
    attitudes are unknowns, so its E13 stays at the same minimum (relative change 1.4e-6
    measured on seed 1), and the recorder's offset is read off its fitted attitudes within 1 ms
    (measured 50.5 ms, SE 0.17 ms)."""
    import yaml

    raw = yaml.safe_load((SCENARIOS / "dipole.yaml").read_text())
    raw["estimators"] = ["ml-joint"]
    plain = simulate(scenario.from_dict(raw), 1)
    raw["motion"]["attitude_delay_s"] = 0.05
    late = simulate(scenario.from_dict(raw), 1)
    a, b = (make_estimator("ml-joint").fit(d) for d in (plain, late))
    assert b.status == "converged"
    assert abs(b.time_offsets[0].tau_s - 0.05) < 1e-3
    truth = late.truth.relative()
    err_a, err_b = (np.linalg.norm(r.params.E13 - truth.E13) for r in (a, b))
    assert abs(err_b - err_a) < 1e-4 * err_a


def test_the_residual_is_continuous_in_tau_next_to_gaps():
    """Held-out blocks leave gaps in the streams. The residual must not jump as tau crosses a
    sample time: a weight that moved with tau (a sample dropping out of the fit as its shifted
    time entered a gap) stopped LM after one iteration at the grid start on BROAD trial 33,
    fold 0 (tau -17.5 ms = 5 samples, G left at 0). The weights are fixed at the start."""
    from magbench.models.attitude_model import I_TAU, N_UNKNOWNS, TimeShiftedProblem

    data = _moving_sensor(4, G_TRUE, tau=0.0)
    block = (np.arange(data.n_samples) // 300) % 4  # 3 s blocks, every 4th held out
    fit = data.take(np.flatnonzero(block != 1))
    x = np.zeros(N_UNKNOWNS)
    x[[0, 4, 8]] = 1.0
    x[I_TAU] = -0.02  # 2 samples at 100 Hz: shifted times on sample times
    problem = TimeShiftedProblem(fit.measurements[:, 0], fit.t, Streams(fit.t, fit.attitudes, fit.trajectory),
                                 np.zeros(3), 47_000.0)
    r0 = problem.residual(x)
    x[I_TAU] -= 1e-9
    assert np.max(np.abs(problem.residual(x) - r0)) < 1.0  # nT: |dr/dtau| ~ 1e4 nT/s here, times 1e-9 s
