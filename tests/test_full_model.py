"""The full measurement model (full_model.py) and the estimators that use all of it (ml-joint,
ti-sym), against finite differences, the noise, and the CRLB."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magbench.analysis.metrics import evaluate
from magbench.bench import runner
from magbench.bench.testing import SCENARIOS, with_changes
from magbench.estimators import make_estimator
from magbench.io import scenario
from magbench.io.estimator_spec import parse_estimator_list
from magbench.models import full_model as fm, kernels
from magbench.sim.simulate import simulate


def random_model(rng, order=3, n=7):
    A = np.eye(3) + 0.02 * rng.standard_normal((4, 3, 3))
    o = 10 * rng.standard_normal((4, 3))
    b0 = np.array([2000.0, 27000.0, -47000.0])
    coeffs = np.concatenate([200 * rng.standard_normal(5), 100 * rng.standard_normal(7),
                             50 * rng.standard_normal(9)])[:fm.n_field(order) - 2]
    R = Rotation.random(n, random_state=7).as_matrix()
    P = np.array([[0.25, 0, 0], [0, 0.25, 0], [-0.25, 0, 0], [0, -0.25, 0]])
    return A, o, b0, coeffs, R, P


def test_centre_gradient_is_the_body_frame_derivative_of_the_model_field():
    rng = np.random.default_rng(5)
    _, _, b0, coeffs, R, _ = random_model(rng, order=3)
    h = 1e-3  # m: the third-order terms leave ~|T3| h^2 / 6 ~ 1e-5 nT/m in the differences
    P = np.array([[h, 0, 0], [-h, 0, 0], [0, h, 0], [0, -h, 0]])
    m, _, _ = fm.evaluate(np.repeat(np.eye(3)[None], 4, axis=0), np.zeros((4, 3)), b0, coeffs, R, P, local=False,
                          jacobians=False)
    m = m.reshape(len(R), 4, 3)  # R^T B(R p_k), body frame
    G = fm.centre_gradient(coeffs, R)
    assert np.allclose(G[:, :, 0], (m[:, 0] - m[:, 1]) / (2 * h), rtol=0, atol=1e-4)
    assert np.allclose(G[:, :, 1], (m[:, 2] - m[:, 3]) / (2 * h), rtol=0, atol=1e-4)
    assert np.allclose(np.trace(G, axis1=1, axis2=2), 0, atol=1e-9) and np.allclose(G, np.swapaxes(G, 1, 2))


@pytest.mark.parametrize("b0", [[27395.351, -2396.783, 47631.397], [0.0, 0.0, 5e4], [-3e4, 0.0, 0.0],
                                [1e4, 1e4, -1e4]])
def test_tangent_is_two_orthonormal_directions_normal_to_b0_times_its_magnitude(b0):
    b0 = np.array(b0)
    t = fm.tangent(b0)
    F2 = b0 @ b0
    assert t.shape == (2, 3)
    assert np.abs(t @ b0).max() <= 1e-15 * F2  # normal to b0 (round-off of |b0|^2)
    assert np.allclose(t @ t.T / F2, np.eye(2), rtol=0, atol=1e-15)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_model_jacobians_match_finite_differences(order):
    rng = np.random.default_rng(3)
    A, o, b0, coeffs, R, P = random_model(rng, order)
    m, Jg, Jl = fm.evaluate(A, o, b0, coeffs, R, P, local=True)
    x = np.concatenate([A.ravel(), o.ravel(), [0, 0], coeffs])
    t = fm.tangent(b0)

    def model(x, phi=None):
        Rx = R if phi is None else R @ Rotation.from_rotvec(phi).as_matrix()
        return fm.evaluate(x[:36].reshape(4, 3, 3), x[36:48].reshape(4, 3), b0 + t.T @ x[48:50], x[50:], Rx, P,
                           local=False, jacobians=False)[0]

    h = 1e-4
    for j in range(len(x)):
        e = np.zeros_like(x)
        e[j] = h
        fd = (model(x + e) - model(x - e)) / (2 * h)
        assert np.allclose(Jg[:, :, j], fd, rtol=1e-6, atol=1e-6 * np.abs(m).max() * h), j
    for a in range(3):
        phi = np.zeros((len(R), 3))
        phi[:, a] = 1e-6
        fd = (model(x, phi) - model(x, -phi)) / 2e-6
        assert np.allclose(Jl[:, :, a], fd, rtol=1e-5, atol=1e-3), a  # nT per rad; readings ~5e4 nT


@pytest.fixture(scope="module")
def random_run():
    """dipole-random.yaml, 6 seeds: ti-sym and ml-joint beside the CRLB (the committed 20-seed
    run is results/dipole-random)."""
    scn = scenario.load(SCENARIOS / "dipole-random.yaml")
    return runner.run(scn, seeds=6, estimators=parse_estimator_list("ti-sym,ml-joint")).trials


@pytest.mark.parametrize("local", [True, False])
def test_normal_equations_from_the_blocks_equal_those_of_the_dense_jacobian(local):
    rng = np.random.default_rng(5)
    A, o, b0, coeffs, R, P = random_model(rng, 3, n=40)
    _, Jg, Jl = fm.evaluate(A, o, b0, coeffs, R, P, local=local)
    _, u, F, L = fm.evaluate_pieces(A, o, b0, coeffs, R, P, local=local)
    r = rng.standard_normal((40, 12))
    H, g, Hll, Hlg, gl = fm.normal_equations(u, F, L, r.reshape(40, 4, 3))
    flat = Jg.reshape(-1, Jg.shape[2])
    np.testing.assert_allclose(H, flat.T @ flat, rtol=0, atol=1e-13 * np.abs(H).max())
    np.testing.assert_allclose(g, flat.T @ r.ravel(), rtol=0, atol=1e-13 * np.abs(g).max())
    if not local:
        assert Hll is None and Hlg is None and gl is None
        return
    JlT = np.swapaxes(Jl, 1, 2)
    np.testing.assert_allclose(Hll, JlT @ Jl, rtol=1e-13)
    np.testing.assert_allclose(Hlg, JlT @ Jg, rtol=1e-13, atol=1e-13 * np.abs(Hlg).max())
    np.testing.assert_allclose(gl, (JlT @ r[:, :, None])[:, :, 0], rtol=1e-13, atol=1e-13 * np.abs(gl).max())


def test_work_arrays_reused_across_calls_change_no_number():
    """A Scratch reused by calls on chunks of other sizes and attitudes (ml-joint's passes) gives
    the numbers of fresh arrays exactly; its arrays are overwritten by the next call."""
    rng = np.random.default_rng(3)
    A, o, b0, coeffs, R, P = random_model(rng, 3, n=50)
    scratch = fm.Scratch()
    r = rng.standard_normal((50, 4, 3))
    for n in (50, 20, 50, 7):  # larger, smaller (views of the same buffers), larger again
        Rn = R[:n] if n != 20 else R[30:]
        fresh = fm.evaluate_pieces(A, o, b0, coeffs, Rn, P, local=True)
        reused = fm.evaluate_pieces(A, o, b0, coeffs, Rn, P, local=True, scratch=scratch)
        for x, y in zip(fresh, reused, strict=True):
            assert np.array_equal(x, y)
        want = fm.normal_equations(*fresh[1:], r[:n])
        got = fm.normal_equations(*reused[1:], r[:n], scratch=scratch)
        for x, y in zip(want, got, strict=True):
            assert np.array_equal(x, y)
    F = reused[2]
    fm.evaluate_pieces(A, o, b0, coeffs, R[:7] @ R[1], P, local=True, scratch=scratch)
    assert not np.array_equal(F, fresh[2])  # the documented contract: a view, valid until the next call


@pytest.mark.parametrize("order", [1, 2, 3])
def test_jacobian_free_products_equal_those_of_the_dense_jacobian(order):
    """global_product (Jg dg) and transpose_readings (Jg^T w), which ml-joint's fused
    linearisation uses instead of the field blocks, against the dense Jacobian: to 1e-12 of the
    largest term (round-off of sums of ~50 terms of up to 5e4 nT)."""
    rng = np.random.default_rng(11)
    A, o, b0, coeffs, R, P = random_model(rng, order, n=30)
    _, Jg, _ = fm.evaluate(A, o, b0, coeffs, R, P, local=False)
    _, u, _, _ = fm.evaluate_pieces(A, o, b0, coeffs, R, P, local=False)
    dg, w = rng.standard_normal(Jg.shape[2]), rng.standard_normal((30, 12))
    want = Jg @ dg
    got = fm.global_product(A, b0, len(coeffs), R, P, u, dg).reshape(30, 12)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(Jg * dg).max())
    want = Jg.reshape(-1, Jg.shape[2]).T @ w.ravel()
    got = fm.transpose_readings(A, b0, len(coeffs), R, P, u, w.reshape(30, 4, 3))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("lam", [1e-3, 0.7])
def test_ml_joint_reduced_system_solves_the_dense_damped_normal_equations(lam, monkeypatch):
    """ml-joint's fused linearisation (Schur terms formed chunk by chunk, Jacobian-free
    back-substitution) against the dense (J^T J + lam D) d = J^T w of the whole Jacobian
    [Jg | blockdiag Jl] (40 samples in chunks of 16, the first attitude held): both
    right-hand sides, for the damping of the pass and another (the rejected-step path), to
    1e-9 relative (the dense system's condition ~1e3 times round-off)."""
    from magbench.estimators import ml_joint

    rng = np.random.default_rng(8)
    A, o, b0, coeffs, R, P = random_model(rng, 3, n=40)
    r, w = rng.standard_normal((40, 12)), rng.standard_normal((40, 12))
    _, Jg, Jl = fm.evaluate(A, o, b0, coeffs, R, P, local=True)
    Jl[0] = 0.0
    n, ng = 40, Jg.shape[2]
    J = np.zeros((n * 12, ng + 3 * n))
    J[:, :ng] = Jg.reshape(-1, ng)
    for i in range(n):
        J[12 * i:12 * i + 12, ng + 3 * i:ng + 3 * i + 3] = Jl[i]
    D = np.diag(J.T @ J).copy()
    D[D == 0] = 1.0
    monkeypatch.setattr(ml_joint, "CHUNK", 16)
    system, *_ = ml_joint.MLJoint._linearise((A, o, b0, coeffs, R), P, r, True, 1e-3)
    for lam_try in (1e-3, lam):
        solve = system.solver(lam_try)
        for rhs, got in ((r, solve()), (w, solve(w))):
            want = np.linalg.solve(J.T @ J + lam_try * np.diag(D), J.T @ rhs.ravel())
            np.testing.assert_allclose(np.concatenate([got[0], got[1].ravel()]), want, rtol=0,
                                       atol=1e-9 * np.abs(want).max())


def test_ti_sym_identifies_everything_under_random_attitudes(random_run):
    g = random_run[random_run.estimator == "ti-sym"]
    assert (g.status == "converged").all()
    assert (g.err_T13 < 1e-4).all() and (g.err_T24 < 1e-4).all()
    assert (g.err_E13 < 2).all() and (g.err_E24 < 2).all()  # nT
    assert (g.jac_rank == g.n_free).all() and (g.n_free == 25).all()  # no gauge held


def test_ml_joint_reaches_the_bound_under_random_attitudes(random_run):
    """Measured on these 6 seeds: E13/E24 efficiency 0.82 / 0.69, model tensor RMSE at most
    0.37 nT/m (the CRLB 0.36). With 6 seeds the MSE of 18 error components has a relative
    standard error of ~33 %, hence the bounds 0.5-1.5 here; the committed 20-seed run is the
    must-show (results/dipole-random)."""
    g = random_run[random_run.estimator == "ml-joint"]
    assert (g.status == "converged").all()
    assert (g.tensor_rmse_model <= 1.0).all()  # nT/m: the bound
    for key in ("E13", "E24"):
        eff = np.mean(g[f"crlb_{key}"] ** 2) / np.mean(g[f"err_{key}"] ** 2)
        assert 0.5 <= eff <= 1.5, (key, eff)


def test_ml_joint_residual_is_the_reading_noise():
    """At the ML solution the residual RMS is sigma sqrt(1 - p / (12 N)), p = 71 + 3 (N - 1)
    unknowns: 0.0866 nT for 0.1 nT noise. Measured 0.0876 and 0.0874 on seeds 1 and 2."""
    scn = scenario.load(SCENARIOS / "dipole-random.yaml")
    data = simulate(scn, 1)
    res = make_estimator("ml-joint").fit(data)
    n = data.n_samples
    expected = 0.1 * np.sqrt(1 - (71 + 3 * (n - 1)) / (12 * n))
    assert res.extra["residual_rms_nT"] == pytest.approx(expected, rel=0.03)
    # The second-order model is too short for this dipole (third-order remainder 0.22 nT):
    short = make_estimator("ml-joint", {"field_order": 2}).fit(data)
    assert short.extra["residual_rms_nT"] > 1.3 * expected


def test_ml_joint_identifies_the_paper_protocol_that_ti_cannot():
    """The paper's three turns: TI leaves E13 wrong by tens of nT, the full model does not
    (measured 0.010-0.024 nT on seeds 1-3, CRLB 0.013 nT)."""
    scn = scenario.load(SCENARIOS / "dipole.yaml")
    data = simulate(scn, 1)
    m_ml = evaluate(make_estimator("ml-joint").fit(data), data)
    m_ti = evaluate(make_estimator("ti-sym").fit(data), data)
    assert m_ml["err_E13"] < 0.1 and m_ml["err_E24"] < 0.1  # nT
    assert m_ti["err_E13"] > 100 * m_ml["err_E13"]


def test_ml_joint_starts_from_noisy_imu_attitudes(tmp_path):
    """5 degree RMS attitude errors at the start: the same solution as from the true attitudes."""
    raw = with_changes(SCENARIOS / "dipole-random.yaml")
    raw["motion"] = {**raw["motion"], "attitude_noise_deg": 5.0}
    noisy = simulate(scenario.from_dict(raw), 1)
    clean = simulate(scenario.load(SCENARIOS / "dipole-random.yaml"), 1)
    angle = (noisy.attitudes * noisy.truth.attitudes.inv()).magnitude()
    assert np.degrees(np.sqrt(np.mean(angle**2))) == pytest.approx(5.0, rel=0.1)
    assert np.array_equal(noisy.measurements, clean.measurements)
    a = make_estimator("ml-joint").fit(noisy)
    b = make_estimator("ml-joint").fit(clean)
    assert a.success
    np.testing.assert_allclose(a.params.as_vector(), b.params.as_vector(), rtol=0, atol=1e-7)


def test_ti_full_is_ti_sym_in_factors_and_finds_the_misalignment():
    """Same objective, factored parameters: the same calibration (measured max difference
    5.5e-8 on dipole-random seed 1) and the rotation of the true T13's QR split to 0.01 deg."""
    from magbench.estimators.ti_full import _factor

    scn = scenario.load(SCENARIOS / "dipole-random.yaml")
    data = simulate(scn, 1)
    sym, full = make_estimator("ti-sym").fit(data), make_estimator("ti-full").fit(data)
    assert full.success and np.abs(sym.params.as_vector() - full.params.as_vector()).max() < 1e-6
    Q, _ = _factor(data.truth.relative().T13)
    truth_deg = np.degrees(Rotation.from_matrix(Q).as_rotvec())
    assert np.abs(np.array(full.extra["misalignment13_deg"]) - truth_deg).max() < 0.01
    assert np.abs(truth_deg).max() > 0.5  # a real misalignment to find (Table 2: up to 2 deg)


def test_ml_joint_damping_rule_reaches_the_plain_rules_minimum_in_fewer_iterations(monkeypatch):
    """The gain-ratio damping (block_lm.LAM_DOWN on a well-predicted step) against the plain
    lam / 3 after every accepted step, both without the geodesic acceleration: same residual,
    fewer iterations (dipole.yaml seed 1)."""
    from magbench.solvers import block_lm

    data = simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)
    fast = make_estimator("ml-joint", {"acceleration": False}).fit(data)
    monkeypatch.setattr(block_lm, "LAM_DOWN", 3.0)
    monkeypatch.setattr(block_lm, "LAM_DOWN_POOR", 3.0)
    plain = make_estimator("ml-joint", {"acceleration": False}).fit(data)
    assert fast.success and plain.success
    assert fast.extra["residual_rms_nT"] == pytest.approx(plain.extra["residual_rms_nT"], abs=1e-9)  # nT
    assert np.linalg.norm(fast.params.E13 - plain.params.E13) < 1e-3  # nT, against a 0.024 nT error
    assert fast.iterations < plain.iterations


def test_reduced_identifiability_from_the_gram_matches_the_qr_singular_values():
    """crlb.reduced_identifiability (Gram eigenvalues) against the QR reduction's singular
    values on ml-joint's Jacobian, summed over two chunks of samples: dipole.yaml (full rank) and
    a uniform field (rank 68 of 71)."""
    from magbench.analysis import crlb
    from magbench.models.identifiability import RANK_RTOL

    rng = np.random.default_rng(3)
    for scn_name in ("dipole", "geomagnetic"):
        data = simulate(scenario.load(SCENARIOS / f"{scn_name}.yaml"), 1)
        A = np.eye(3) + 0.01 * rng.standard_normal((4, 3, 3))
        o = 5 * rng.standard_normal((4, 3))
        b0 = np.mean(np.einsum("nij,nj->ni", data.attitudes.as_matrix(), data.measurements[:, 0]), axis=0)
        coeffs = np.zeros(21)  # a uniform field
        if scn_name == "dipole":  # a gradient of a few hundred nT/m, as in random_model
            coeffs = np.concatenate([200 * rng.standard_normal(5), 100 * rng.standard_normal(7),
                                     50 * rng.standard_normal(9)])
        _, Jg, Jl = fm.evaluate(A, o, b0, coeffs, data.attitudes.as_matrix(), data.positions, local=True)
        Jl[0] = 0.0
        sv = crlb._reduce_qr([(Jg, Jl)], Jg.shape[2])[1]
        got = crlb.reduced_identifiability([(Jg[:500], Jl[:500]), (Jg[500:], Jl[500:])])
        assert got["jac_rank"] == int(np.sum(sv > RANK_RTOL * sv[0]))
        if got["jac_rank"] == len(sv):
            assert got["jac_cond"] == pytest.approx(sv[0] / sv[-1], rel=1e-6)
    assert got["jac_rank"] == 68


def test_ml_joint_blocks_cover_the_samples_once():
    """chunks(n): consecutive blocks of CHUNK samples from 0 to n; a last block below
    CHUNK_TAIL x CHUNK joins the one before, so no block is shorter than that unless it is the
    only one."""
    from magbench.estimators import ml_joint

    C = ml_joint.CHUNK
    for n in (1, C - 1, C, C + 1, C + int(ml_joint.CHUNK_TAIL * C), 1080, 10_000, 100_000, 1_000_000):
        blocks = ml_joint.chunks(n)
        assert blocks[0].start == 0 and blocks[-1].stop == n
        assert all(a.stop == b.start for a, b in zip(blocks[:-1], blocks[1:], strict=True))
        sizes = [b.stop - b.start for b in blocks]
        assert all(s == C for s in sizes[:-1])
        assert len(sizes) == 1 or ml_joint.CHUNK_TAIL * C <= sizes[-1] < (1 + ml_joint.CHUNK_TAIL) * C
    assert len(ml_joint.chunks(1080)) == 1 and len(ml_joint.chunks(C + int(ml_joint.CHUNK_TAIL * C))) == 2


def test_ml_joint_is_the_same_whatever_the_jacobian_block_size(monkeypatch):
    """The normal equations and the Schur complement are summed over blocks of CHUNK samples:
    two blocks of 500 and 580 samples (a last block of 80 joins the one before) give the fit of
    one block (dipole-random seed 1, N = 1080) to round-off (the sums' order)."""
    from magbench.estimators import ml_joint

    data = simulate(scenario.load(SCENARIOS / "dipole-random.yaml"), 1)
    one = make_estimator("ml-joint").fit(data)
    monkeypatch.setattr(ml_joint, "CHUNK", 500)
    assert [(ix.start, ix.stop) for ix in ml_joint.chunks(1080)] == [(0, 500), (500, 1080)]
    two = make_estimator("ml-joint").fit(data)
    assert two.iterations == one.iterations
    assert two.extra["residual_rms_nT"] == pytest.approx(one.extra["residual_rms_nT"], abs=1e-12)  # nT
    np.testing.assert_allclose(two.params.E13, one.params.E13, rtol=0, atol=1e-9)  # nT
    assert two.identifiability.jac_rank == one.identifiability.jac_rank == 71


def test_schur_identifiability_matches_the_projected_gram():
    """crlb.schur_identifiability (ml-joint's: the Schur complement of the normal equations it
    forms anyway) against reduced_identifiability (the Gram of the projected Jacobian) at one
    point of dipole.yaml seed 1 and of a uniform field (rank 68 of 71): the same rank, the
    condition to 1e-4 (the subtraction's round-off: ~1e-16 of the largest entry, on a smallest
    eigenvalue ~1e-8 of it; measured 6e-6 on dipole seed 1)."""
    from magbench.analysis import crlb
    from magbench.estimators.ml_joint import MLJoint

    rng = np.random.default_rng(3)
    for scn_name in ("dipole", "geomagnetic"):
        data = simulate(scenario.load(SCENARIOS / f"{scn_name}.yaml"), 1)
        A = np.eye(3) + 0.01 * rng.standard_normal((4, 3, 3))
        o = 5 * rng.standard_normal((4, 3))
        R = data.attitudes.as_matrix()
        b0 = np.mean(np.einsum("nij,nj->ni", R, data.measurements[:, 0]), axis=0)
        coeffs = np.zeros(21) if scn_name == "geomagnetic" else np.concatenate(
            [200 * rng.standard_normal(5), 100 * rng.standard_normal(7), 50 * rng.standard_normal(9)])
        _, Jg, Jl = fm.evaluate(A, o, b0, coeffs, R, data.positions, local=True)
        Jl[0] = 0.0
        want = crlb.reduced_identifiability([(Jg, Jl)])
        got = MLJoint._identifiability(A, o, b0, coeffs, R, data.positions, True)
        assert got["jac_rank"] == want["jac_rank"]
        if want["jac_rank"] == 71:
            assert got["jac_cond"] == pytest.approx(want["jac_cond"], rel=1e-4)
    assert got["jac_rank"] == 68


def _record_minimize(monkeypatch) -> list:
    """Every block_lm.minimize result of ml-joint's fits from now on, in order (the state is
    each one's [0])."""
    from magbench.estimators import ml_joint

    answer, real_minimize = [], ml_joint.block_lm.minimize
    monkeypatch.setattr(ml_joint.block_lm, "minimize",
                        lambda *a, **k: answer.append(real_minimize(*a, **k)) or answer[-1])
    return answer


@pytest.mark.parametrize("attitudes", ["estimate", "fixed"])
def test_ml_joint_identifiability_from_its_last_linearisation_is_the_extra_pass(attitudes, monkeypatch):
    """When the fit stops because no step lowers the cost, its last linearisation was at the
    answer, and the identifiability comes from it (J^T J and the undamped Schur terms formed in
    that pass) instead of a pass of its own: the extra pass is not run, and run at the answer
    (the solver's returned state) it gives the same numbers bit for bit (dipole.yaml seed 1)."""
    from magbench.estimators import ml_joint

    data = simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)
    extra, real_pass = [], ml_joint.MLJoint._identifiability
    monkeypatch.setattr(ml_joint.MLJoint, "_identifiability", staticmethod(lambda *a: extra.append(1) or real_pass(*a)))
    answer = _record_minimize(monkeypatch)
    res = make_estimator("ml-joint", {"attitudes": attitudes, "time_offset": False}).fit(data)
    assert res.message.startswith("no step lowers the cost") and extra == []
    state = answer[0][0]
    want = real_pass(*state, data.positions, attitudes == "estimate", None, kernels.library("full_model"))  # as the fit
    assert dataclasses.asdict(res.identifiability) == want
    assert res.identifiability.jac_rank == 71


def test_rotate_field_with_the_attitudes_changes_no_reading():
    """The world frame's gauge: the field turned by Q (full_model.rotate_field) read with every
    attitude turned, R_i -> Q R_i, gives the same readings, to round-off (3e-16 of |m| here)."""
    rng = np.random.default_rng(1)
    A = np.eye(3) + 0.01 * rng.standard_normal((4, 3, 3))
    o, b0 = rng.standard_normal((4, 3)), np.array([2e4, 1e3, -4e4])
    coeffs = np.concatenate([200 * rng.standard_normal(5), 100 * rng.standard_normal(7), 50 * rng.standard_normal(9)])
    R = Rotation.random(50, random_state=2).as_matrix()
    P = 0.1 * np.array([[1.0, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])
    Q = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    b1, c1 = fm.rotate_field(b0, coeffs, Q)
    m0 = fm.evaluate(A, o, b0, coeffs, R, P, local=False, jacobians=False)[0]
    m1 = fm.evaluate(A, o, b1, c1, Q @ R, P, local=False, jacobians=False)[0]
    np.testing.assert_allclose(m1, m0, rtol=0, atol=1e-9)  # nT, of |m| ~ 4.5e4
    assert np.linalg.norm(b1) == pytest.approx(np.linalg.norm(b0), rel=1e-15)


def test_ml_joint_gauge_step_recovers_a_turn_of_the_world_frame(monkeypatch):
    """ml-joint's answer on dipole-random seed 1 turned along the gauge orbit by 1 mrad (the field
    and every attitude but the held first): only sample 0's readings change, and the gauge step
    turns it back, the field coefficients to 1e-6 of their size and the cost to round-off.
    With the step on at every size (GAUGE_MIN_SAMPLES = 0) the fit reaches the same minimum."""
    from magbench.estimators import ml_joint

    data = simulate(scenario.load(SCENARIOS / "dipole-random.yaml"), 1)
    answer = _record_minimize(monkeypatch)
    plain = make_estimator("ml-joint", {"time_offset": False}).fit(data)
    A, o, b0, coeffs, R = answer[0][0]
    y = data.measurements.reshape(data.n_samples, -1)

    def cost(state):
        m = np.concatenate([fm.evaluate(*state[:4], state[4][s:s + 500], data.positions, local=False,
                                        jacobians=False)[0] for s in range(0, len(R), 500)])
        return 0.5 * float(np.sum((y - m) ** 2))

    Q = Rotation.from_rotvec([1e-3, -5e-4, 2e-4]).as_matrix()
    b1, c1 = fm.rotate_field(b0, coeffs, Q)
    R1 = Q @ R
    R1[0] = R[0]
    turned = (A, o, b1, c1, R1)
    assert cost(turned) > cost(answer[0][0]) * (1 + 1e-6)
    back = ml_joint.MLJoint._gauge_step(turned, y[0], data.positions)
    np.testing.assert_allclose(back[3], coeffs, rtol=0, atol=1e-6 * np.abs(coeffs).max())
    # turned and back, the attitudes carry ~1e-16 of round-off each: readings ~1e-11 nT, and the
    # cost sum_i r_i dm_i ~1e-10 nT^2 of its 50 nT^2
    assert cost(back) == pytest.approx(cost(answer[0][0]), rel=1e-11)
    np.testing.assert_array_equal(back[4][0], R[0])  # the held attitude stays
    monkeypatch.setattr(ml_joint, "GAUGE_MIN_SAMPLES", 0)
    stepped = make_estimator("ml-joint", {"time_offset": False}).fit(data)
    assert stepped.cost == pytest.approx(plain.cost, rel=1e-11)
    assert stepped.iterations <= plain.iterations
    np.testing.assert_allclose(stepped.params.E13, plain.params.E13, rtol=0, atol=1e-6)  # nT


def test_ml_joint_geodesic_acceleration_reaches_the_same_minimum_in_fewer_iterations():
    """With the geodesic acceleration (default) against without: same residual and E13, fewer
    iterations (measured 7 against 14 on dipole.yaml seed 1)."""
    data = simulate(scenario.load(SCENARIOS / "dipole.yaml"), 1)
    acc = make_estimator("ml-joint").fit(data)
    plain = make_estimator("ml-joint", {"acceleration": False}).fit(data)
    assert acc.success and plain.success
    assert acc.extra["residual_rms_nT"] == pytest.approx(plain.extra["residual_rms_nT"], abs=1e-9)  # nT
    assert np.linalg.norm(acc.params.E13 - plain.params.E13) < 1e-3  # nT, against a 0.024 nT error
    assert acc.iterations < plain.iterations


def _random_attitudes(n: int, seed: int):
    """dipole-random.yaml's field and errors under n random attitudes."""
    from magbench.io.schema import RandomMotion

    scn = scenario.load(SCENARIOS / "dipole-random.yaml")
    return simulate(scn.model_copy(update={"motion": RandomMotion(protocol="random", samples=n)}), seed)


def test_ml_joint_coarse_to_fine_reaches_the_cold_start_minimum(monkeypatch):
    """From COARSE_MIN_SAMPLES samples ml-joint starts from its fit on every 10th sample: at 10^4
    random attitudes (seed 1) the same minimum as the cold start (COARSE_MIN_SAMPLES raised:
    cost to 1e-11 relative, ten times the LM's ftol; E13, T13 to 1e-6 nT, nT/m) in fewer
    iterations on all samples. A coarse level that stops short (the iteration limit) falls back
    to the cold start."""
    from magbench.estimators import ml_joint

    data = _random_attitudes(10_000, 1)
    warm = make_estimator("ml-joint").fit(data)
    assert warm.extra["coarse_levels"] == [(1_000, 7)]
    monkeypatch.setattr(ml_joint, "COARSE_MIN_SAMPLES", 10**9)
    cold = make_estimator("ml-joint").fit(data)
    assert cold.extra["coarse_levels"] == []
    assert warm.success and cold.success
    assert warm.cost == pytest.approx(cold.cost, rel=1e-11)
    np.testing.assert_allclose(warm.params.E13, cold.params.E13, rtol=0, atol=1e-6)  # nT
    np.testing.assert_allclose(warm.params.T13, cold.params.T13, rtol=0, atol=1e-6)
    assert warm.iterations < cold.iterations
    assert warm.identifiability.jac_rank == cold.identifiability.jac_rank == 71
    monkeypatch.undo()
    short = make_estimator("ml-joint", {"max_iter": 3}).fit(data)
    assert short.extra["coarse_levels"] == [] and short.status == "not_converged"


def test_ml_joint_coarse_to_fine_avoids_the_cold_starts_local_minimum(monkeypatch):
    """10^4 random attitudes, seed 1012 (one of the 3 of seeds 1000-1019 where the cold start
    stops in a local minimum): from coarse to fine the cost is the noise's, 0.5 sigma^2 (12 N -
    3 (N - 1) - 71) with sigma = 0.1 nT, to 3 % (its chi-square spread is 0.5 %); the cold start
    (COARSE_MIN_SAMPLES raised) stops above 1.5 times that (measured 714.7 against 449.6 nT^2)."""
    from magbench.estimators import ml_joint

    n = 10_000
    data = _random_attitudes(n, 1012)
    noise = 0.5 * 0.1**2 * (12 * n - 3 * (n - 1) - 71)  # nT^2
    warm = make_estimator("ml-joint").fit(data)
    assert warm.cost == pytest.approx(noise, rel=0.03)
    monkeypatch.setattr(ml_joint, "COARSE_MIN_SAMPLES", 10**9)
    cold = make_estimator("ml-joint").fit(data)
    assert cold.cost > 1.5 * noise


def test_pseudo_factor3_is_numpys_pseudo_inverse_as_a_symmetric_product():
    """block_lm.pseudo_factor3 on 3 x 3 positive semi-definite blocks, well conditioned (the
    Cholesky path), near singular and exactly singular (the eigh path: a uniform field's turn
    about B): C^T C equals numpy's pinv(hermitian=True) at the same rcond, to 1e-12 of the
    largest entry of each inverse; a zero block gives zeros."""
    from magbench.solvers.block_lm import pseudo_factor3

    rng = np.random.default_rng(4)
    V = Rotation.random(60, random_state=5).as_matrix()
    w = np.abs(rng.standard_normal((60, 3))) + 0.1
    w[20:40, 0] = 1e-14 * w[20:40, 2]  # below rcond x the largest: dropped
    w[40:59, 0] = 0.0
    w[59] = 0.0
    M = V @ (w[:, :, None] * np.swapaxes(V, 1, 2))
    C, inv = pseudo_factor3(M, 1e-12)
    want = np.linalg.pinv(M, rcond=1e-12, hermitian=True)
    for got in (inv, np.swapaxes(C, 1, 2) @ C):
        scale = np.abs(want).max(axis=(1, 2), keepdims=True)
        scale[scale == 0] = 1.0
        np.testing.assert_allclose(got / scale, want / scale, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(inv[59], np.zeros((3, 3)))


def test_ml_joint_identifiability_in_a_uniform_field_is_the_projected_jacobians(monkeypatch):
    """geomagnetic.yaml seed 1 (a uniform field): ml-joint's reported rank is that of the
    column-scaled Jacobian with the attitudes projected out (crlb.reduced_identifiability, an
    independent route) at its answer: 68 of 71. Numpy's pinv of the near-singular attitude
    blocks left eigenvalues of -1.6e-8 of the largest in the Schur complement and gave 69."""
    from magbench.analysis import crlb

    data = simulate(scenario.load(SCENARIOS / "geomagnetic.yaml"), 1)
    answer = _record_minimize(monkeypatch)
    res = make_estimator("ml-joint", {"time_offset": False}).fit(data)
    A, o, b0, coeffs, R = answer[-1][0]
    _, Jg, Jl = fm.evaluate(A, o, b0, coeffs, R, data.positions, local=True)
    Jl[0] = 0.0
    want = crlb.reduced_identifiability([(Jg, Jl)])
    assert res.identifiability.jac_rank == want["jac_rank"] == 68
