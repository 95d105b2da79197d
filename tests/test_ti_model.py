"""The shared TI residual: its derivatives, the structured curvature term, gauge handling."""

import casadi as ca
import numpy as np
import pytest

from magbench.estimators import make_estimator
from magbench.models.geometry import pair_baselines
from magbench.models.tensor import array_tensor, invariants
from magbench.models.ti_model import (
    curvature_map,
    data_matrix,
    features,
    free_basis,
    gauge_rows,
    sample_functions,
    sample_hessian,
    start_point,
    to_physical,
)
from magbench.sim.simulate import simulate


@pytest.fixture(scope="module")
def small(dipole):
    return simulate(dipole, 1).take(slice(0, 1080, 20))  # 54 samples spread over the 3 turns


def test_residual_is_I1_minus_c_of_the_tensor_module(small):
    z = start_point(small, "vmf", 0.5, 0.5)
    f_r, _ = sample_functions()
    r = np.asarray(f_r.map(small.n_samples)(z, ca.DM(data_matrix(small.measurements)), [2, 2])).ravel()
    cal, c = to_physical(z)
    _, I1, _ = invariants(array_tensor(small.measurements, small.positions, cal))
    assert np.allclose(r * 1e4, I1 - c, rtol=1e-12, atol=1e-6)


def test_structured_curvature_equals_the_per_sample_hessians(small):
    n = small.n_samples
    z = start_point(small, "vmf", 0.5, 0.5) + np.random.default_rng(0).normal(size=25) * 1e-3
    _, f_rj = sample_functions()
    r, J = f_rj.map(n)(z, ca.DM(data_matrix(small.measurements)), [2, 2])
    r, J = np.asarray(r).ravel(), np.asarray(J).reshape(n, 25)
    h = sample_hessian()
    full = sum(np.asarray(h(z, small.measurements[i].reshape(12), [2, 2])) for i in range(n))
    U = features(small.measurements)
    H2 = (curvature_map(0.5, 0.5) @ ((U * r[:, None]).T @ U).ravel(order="F")).reshape(25, 25, order="F")
    assert np.allclose(J.T @ J + H2, full, rtol=1e-12, atol=1e-12 * np.abs(full).max())


def test_gauge_rows_are_invisible_to_I1_exactly_for_E(small):
    # Moving along the exact gauge direction leaves every residual unchanged.
    z = start_point(small, "vmf", 0.5, 0.5)
    f_r, _ = sample_functions()
    D = ca.DM(data_matrix(small.measurements))
    step = gauge_rows(0.5, 0.5, "exact")[0]
    r0 = np.asarray(f_r.map(small.n_samples)(z, D, [2, 2])).ravel()
    r1 = np.asarray(f_r.map(small.n_samples)(z + 0.3 * step / np.linalg.norm(step), D, [2, 2])).ravel()
    assert np.allclose(r0, r1, rtol=0, atol=1e-9 * np.abs(r0).max())
    B = free_basis(0.5, 0.5, "bxy-split")
    assert B.shape == (25, 21) and np.allclose(gauge_rows(0.5, 0.5, "bxy-split") @ B, 0)


def test_solvers_hessians_and_jit_reach_the_same_minimum(dipole):
    data = simulate(dipole, 2)
    ipopt = {}
    gn = make_estimator("ti-casadi", {**ipopt, "formulation": "samples"}).fit(data)
    ex = make_estimator("ti-casadi", {**ipopt, "formulation": "samples", "hessian": "exact"}).fit(data)
    jit = make_estimator("ti-casadi", {**ipopt, "formulation": "samples", "jit": True}).fit(data)
    mom = make_estimator("ti-casadi", ipopt).fit(data)
    mom_ex = make_estimator("ti-casadi", {**ipopt, "hessian": "exact"}).fit(data)
    newton = make_estimator("ti-newton").fit(data)
    assert all(r.success for r in (gn, ex, jit, mom, mom_ex, newton))
    # ti-casadi is IPOPT's solve (its words in the message), ti-newton is not.
    assert all(r.message.startswith("IPOPT: Solve_Succeeded") and r.extra["solver"] == "ipopt"
               for r in (gn, ex, jit, mom, mom_ex))
    assert newton.message.startswith("Newton decrement")
    # One minimum. Measured on seeds 2-3: costs equal to 1e-11 relative, T13 to 3e-9, E13 to
    # 2.5e-4 nT (IPOPT's tolerance along the flat valley); JIT code is bit-identical.
    assert ex.cost == pytest.approx(gn.cost, rel=1e-9)
    assert np.allclose(ex.params.T13, gn.params.T13, atol=1e-7) and np.allclose(ex.params.E13, gn.params.E13, atol=1e-3)
    assert np.allclose(jit.params.as_vector(), gn.params.as_vector(), rtol=1e-12, atol=1e-12)
    for m in (mom, mom_ex, newton):
        assert m.cost == pytest.approx(gn.cost, rel=1e-9)
        assert np.allclose(m.params.T13, gn.params.T13, atol=1e-7)
        assert np.allclose(m.params.E13, gn.params.E13, atol=1e-3)
    # Newton stops at the working-precision minimum: never above IPOPT's cost by more than the
    # cost's round-off. Measured at seed 2 over 200 evaluations within 1e-15 of the minimum: the
    # per-sample cost varies by 3.6e-12 relative (sd 7e-13), the moment form's by 6e-12 (sd
    # 1.2e-12), so the per-sample cost of Newton's solution is compared, with 1e-11.
    f_r, _ = sample_functions()
    q = [1 / d for d in pair_baselines(data.positions)]
    r = np.asarray(f_r.map(data.n_samples)(newton.x, ca.DM(data_matrix(data.measurements)), q)).ravel()
    assert 0.5 * float(r @ r) <= gn.cost * (1 + 1e-11)
    assert newton.identifiability.jac_rank == gn.identifiability.jac_rank == 21
    assert newton.identifiability.jac_cond == pytest.approx(gn.identifiability.jac_cond, rel=1e-3)


def test_moment_objective_equals_the_per_sample_objective(dipole):
    from magbench.models import ti_moments

    data = simulate(dipole, 4)
    z0 = start_point(data, "vmf", 0.5, 0.5)
    B = free_basis(0.5, 0.5, "bxy-split")
    w, p, f, grad, hess = ti_moments.nlp_functions(B.shape[1], "exact")
    F = ca.Function("f", [w, p], [f, grad, hess])
    pv = ti_moments.parameters(ti_moments.moments(data.measurements, z0), 0.5, 0.5, z0, B)
    f_r, f_rj = sample_functions()
    D = ca.DM(data_matrix(data.measurements))
    for scale in (0.0, 1e-3, 1e-1):  # at the start, near it and far away
        wv = np.random.default_rng(5).normal(size=B.shape[1]) * scale
        fm, gm, _ = (np.asarray(a) for a in F(wv, pv))
        r, J = f_rj.map(data.n_samples)(z0 + B @ wv, D, [2, 2])
        r, J = np.asarray(r).ravel(), np.asarray(J).reshape(-1, 25) @ B
        # Measured agreement ~1e-14 relative; the centred moments keep it there.
        assert fm.item() == pytest.approx(0.5 * r @ r, rel=1e-10)
        assert np.allclose(gm.ravel(), J.T @ r, rtol=1e-8, atol=1e-10 * np.abs(J.T @ r).max())


def test_moments_are_chunk_independent(dipole, monkeypatch):
    from magbench.models import ti_moments

    data = simulate(dipole, 4)
    z0 = start_point(data, "vmf", 0.5, 0.5)
    whole = ti_moments.moments(data.measurements, z0)
    monkeypatch.setattr(ti_moments, "CHUNK", 100)  # 11 blocks, the last one short
    blocks = ti_moments.moments(data.measurements, z0)
    # sigma comes from the first block, so compare the scale-free objective ingredients.
    scale = np.outer(*(2 * [blocks.sigma[ti_moments._IU[0]] * blocks.sigma[ti_moments._IU[1]]]))
    ref = np.outer(*(2 * [whole.sigma[ti_moments._IU[0]] * whole.sigma[ti_moments._IU[1]]]))
    assert np.allclose(blocks.S_c * scale, whole.S_c * ref, rtol=1e-9, atol=1e-9 * np.abs(whole.S_c * ref).max())
