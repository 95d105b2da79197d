"""The moment-form TI objectives against their per-sample definitions, and the Newton solver."""

import casadi as ca
import numpy as np
import pytest

from magbench.estimators import make_estimator
from magbench.estimators.ti_sym import noise_weights, sym_data, sym_function
from magbench.models import ti_moments
from magbench.models.ti_model import RESIDUAL_SCALE, data_matrix, free_basis, sample_functions, start_point
from magbench.sim.simulate import simulate
from magbench.solvers import newton


@pytest.fixture(scope="module")
def data(dipole):
    return simulate(dipole, 3)


def _sample_form(data, z):
    """f, gradient and J^T J of the ti-sym objective from its per-sample residuals (in z)."""
    z0 = start_point(data, "vmf", 0.5, 0.5)
    r, J = sym_function().map(data.n_samples)(z, ca.DM(sym_data(data, z0, 0.5, 0.5)))
    r = np.asarray(r).ravel(order="F")
    J = np.asarray(J).reshape(2, data.n_samples, 25).transpose(1, 0, 2).reshape(-1, 25)  # block k: sample k
    return 0.5 * r @ r, J.T @ r, J.T @ J


@pytest.mark.parametrize("scale", [0.0, 1e-4, 1e-2])  # at the start, near it and far from it
def test_weighted_moment_objective_with_symmetry_equals_the_per_sample_one(data, scale):
    z0 = start_point(data, "vmf", 0.5, 0.5)
    w_I, w_s = noise_weights(data, z0, 0.5, 0.5)
    obj = ti_moments.MomentObjective(ti_moments.moments(data.measurements, z0, weights=w_I / RESIDUAL_SCALE),
                                     0.5, 0.5, z0, np.eye(25), sym_weight=w_s)
    w = np.random.default_rng(7).normal(size=25) * scale
    f_s, g_s, JtJ = _sample_form(data, z0 + w)
    f, g, H_gn = obj.derivatives(w, gauss_newton=True)
    # Measured (seed 3): f to 7e-15 relative, g to 2e-13 and J^T J to 1e-13 of their largest
    # entries; the tolerances leave room for the moments' cancellation on other data.
    assert f == pytest.approx(f_s, rel=1e-10)
    assert np.allclose(g, g_s, rtol=0, atol=1e-8 * np.abs(g_s).max())
    assert np.allclose(H_gn, JtJ, rtol=0, atol=1e-8 * np.abs(JtJ).max())


# Two baselines in one process: the objective's coefficients are cached per (1/d13, 1/d24, B).
@pytest.mark.parametrize("d13, d24", [(0.5, 0.5), (0.4, 0.7), (0.5, 0.5)])
def test_exact_hessian_and_line_quartic_match_the_function_values(data, d13, d24):
    z0 = start_point(data, "vmf", d13, d24)
    B = free_basis(d13, d24, "bxy-split")
    obj = ti_moments.MomentObjective(ti_moments.moments(data.measurements, z0), d13, d24, z0, B,
                                     scale=RESIDUAL_SCALE**2)
    rng = np.random.default_rng(3)
    w, d = rng.normal(size=B.shape[1]) * 1e-4, rng.normal(size=B.shape[1]) * 1e-4
    f, g, H = obj.derivatives(w)
    # The per-sample TI cost (ti_model's residual) at w.
    f_r, _ = sample_functions()
    f_all = f_r.map(data.n_samples)
    r = np.asarray(f_all(z0 + B @ w, ca.DM(data_matrix(data.measurements)), [1 / d13, 1 / d24])).ravel()
    assert f == pytest.approx(0.5 * r @ r, rel=1e-10)
    # Central differences of the exact gradient (step 1e-7; measured agreement 1e-8 of max |H|,
    # the differences' round-off).
    h = 1e-7
    fd = np.column_stack([(obj.derivatives(w + h * e)[1] - obj.derivatives(w - h * e)[1]) / (2 * h)
                          for e in np.eye(B.shape[1])])
    assert np.allclose(H, fd, rtol=0, atol=1e-6 * np.abs(H).max())
    coeffs = obj.along(w, d)
    for t in (-2.0, 0.3, 1.0, 5.0):
        assert np.polyval(coeffs, t) == pytest.approx(obj.value(w + t * d), rel=1e-10)


def test_cubic_roots_and_line_minimum():
    rng = np.random.default_rng(11)
    for _ in range(200):
        c = rng.normal(size=4)
        ref = sorted(r.real for r in np.roots(c) if abs(r.imag) < 1e-9)
        got = sorted(newton._cubic_roots(*c))
        assert len(got) == len(ref) and np.allclose(got, ref, rtol=1e-8, atol=1e-9)
    assert sorted(newton._cubic_roots(1.0, -6.0, 11.0, -6.0)) == pytest.approx([1.0, 2.0, 3.0], abs=1e-12)
    # q(t) = (t - 2)^2 (t + 1)^2 - 5 t^0 ... minimum over t > 0 at t = 2.
    q = np.polymul(np.polymul([1, -2], [1, -2]), np.polymul([1, 1], [1, 1]))
    assert newton.line_minimum(tuple(q)) == pytest.approx(2.0, abs=1e-12)


class Rosenbrock:
    """f = 0.5 [(10 (y - x^2))^2 + (1 - x)^2]: a quartic with a curved valley, minimum at (1, 1)."""

    def derivatives(self, w, gauss_newton=False):
        x, y = w
        r = np.array([10 * (y - x * x), 1 - x])
        J = np.array([[-20 * x, 10.0], [-1.0, 0.0]])
        H = J.T @ J + (0.0 if gauss_newton else r[0] * np.array([[-20.0, 0], [0, 0]]))
        return 0.5 * float(r @ r), J.T @ r, H

    def acceleration(self, w, d):
        """Geodesic acceleration: J^T J acc = -J^T r''(d, d), r'' = (-20 d_x^2, 0)."""
        J = np.array([[-20 * w[0], 10.0], [-1.0, 0.0]])
        return -np.linalg.solve(J.T @ J, J.T @ np.array([-20 * d[0] ** 2, 0.0]))

    def along(self, w, d, acc=None):
        t = np.polynomial.Polynomial
        h = np.zeros(2) if acc is None else 0.5 * np.asarray(acc)
        x, y = t([w[0], d[0], h[0]]), t([w[1], d[1], h[1]])
        c = (0.5 * ((10 * (y - x * x)) ** 2 + (1 - x) ** 2)).coef
        n = 5 if acc is None else 9
        return tuple(np.pad(c, (0, n - len(c)))[:n][::-1])


def test_newton_minimises_a_curved_quartic_and_reports_its_status():
    w, info = newton.minimize(Rosenbrock(), np.array([-1.2, 1.0]))
    assert info.status == "converged" and np.allclose(w, [1.0, 1.0], atol=1e-8)
    assert info.iterations < 30 and info.nfev == info.iterations + 1
    _, info = newton.minimize(Rosenbrock(), np.array([-1.2, 1.0]), max_iter=2)
    assert info.status == "not_converged" and info.iterations == 2
    _, info = newton.minimize(Rosenbrock(), np.array([np.nan, 1.0]))
    assert info.status == "failed"


def test_curved_steps_follow_rosenbrocks_valley():
    """The geodesic path w + t d + t^2/2 acc bends with the valley y = x^2: measured 6 steps
    to (1, 1) against 14 along straight lines, from (-1.2, 1)."""
    w, info = newton.minimize(Rosenbrock(), np.array([-1.2, 1.0]), accelerate=True)
    _, straight = newton.minimize(Rosenbrock(), np.array([-1.2, 1.0]))
    assert info.status == "converged" and np.allclose(w, [1.0, 1.0], atol=1e-8)
    assert info.iterations < straight.iterations


def test_curve_minimum_finds_the_polynomials_minimum():
    rng = np.random.default_rng(5)
    t = np.geomspace(1 / 64, 64, 400_001)
    for _ in range(100):
        # (t - a)^2 (1 + u(t / a)^2), u a random cubic: degree 8 and bounded below like the
        # objective along a path, its minimum (0 at t = a) wider than the grid's spacing.
        a = float(np.exp(rng.uniform(np.log(0.1), np.log(20))))
        u = np.polynomial.Polynomial(rng.uniform(-1, 1, size=4) / 4)(np.polynomial.Polynomial([0, 1 / a]))
        p = (np.polynomial.Polynomial([-a, 1]) ** 2 * (1 + u**2)).coef[::-1]
        t_min = newton.curve_minimum(tuple(p))
        assert t_min is not None
        brute = np.polyval(p, t).min()
        assert np.polyval(p, t_min) <= brute + 1e-12 * np.polyval(p, 0.0)
    # a minimum beyond the searched range is left to the straight line
    assert newton.curve_minimum(tuple(np.pad(np.polymul([1, -100.0], [1, -100.0]), (6, 0)))) is None


def test_ti_sym_acceleration_and_curve_match_the_per_sample_residuals(data):
    z0 = start_point(data, "vmf", 0.5, 0.5)
    w_I, w_s = noise_weights(data, z0, 0.5, 0.5)
    obj = ti_moments.MomentObjective(ti_moments.moments(data.measurements, z0, weights=w_I / RESIDUAL_SCALE),
                                     0.5, 0.5, z0, np.eye(25), sym_weight=w_s)
    rng = np.random.default_rng(9)
    w, d = rng.normal(size=25) * 1e-3, rng.normal(size=25) * 1e-3
    # r is quadratic in z, so its second difference along d is exact but for round-off.
    rf = sym_function().map(data.n_samples)
    D = ca.DM(sym_data(data, z0, 0.5, 0.5))

    def r_at(z):
        return np.asarray(rf(z, D)[0]).ravel(order="F")

    r_dd = r_at(z0 + w + d) + r_at(z0 + w - d) - 2 * r_at(z0 + w)
    J = np.asarray(rf(z0 + w, D)[1]).reshape(2, data.n_samples, 25).transpose(1, 0, 2).reshape(-1, 25)  # as r_at
    acc_ref = -np.linalg.solve(J.T @ J, J.T @ r_dd)
    acc = obj.acceleration(w, d)
    # Measured: agreement to 7e-12 of max |acc| (the second difference's round-off).
    assert np.allclose(acc, acc_ref, rtol=0, atol=1e-8 * np.abs(acc_ref).max())
    coeffs = obj.along(w, d, acc)
    assert len(coeffs) == 9
    for t in (-1.5, 0.3, 1.0, 2.5):
        assert np.polyval(coeffs, t) == pytest.approx(obj.value(w + t * d + 0.5 * t * t * acc), rel=1e-10)


def test_ti_sym_newton_reaches_the_per_sample_minimum(dipole):
    """Seed 1: MINPACK on the per-sample residuals and Newton on the moments find one minimum
    (measured: costs equal to 1e-12, T to 1e-9, E to 1e-4 nT). On seeds 14 and 18 MINPACK stops
    at a higher cost (223.03 against 222.31, 480.37 against 480.05): on seeds 1-20 Newton's
    result is never the worse one."""
    data = simulate(dipole, 1)
    nw, lm = make_estimator("ti-sym").fit(data), make_estimator("ti-sym", {"solver": "lm"}).fit(data)
    assert nw.success and lm.success
    assert nw.cost <= lm.cost * (1 + 1e-12)
    assert nw.cost == pytest.approx(lm.cost, rel=1e-10)
    assert np.allclose(nw.params.T13, lm.params.T13, atol=1e-7) and np.allclose(nw.params.E13, lm.params.E13, atol=1e-2)
    assert nw.identifiability.jac_rank == lm.identifiability.jac_rank == 25


def test_ti_newton_reaches_ipopts_minimum_where_exact_newton_did_not(dipole):
    """Seed 10: exact Newton from the VMF start ended at cost 0.04881, IPOPT at 0.04774; with
    the Gauss-Newton steps first, Newton reaches IPOPT's minimum (measured: to 1e-12)."""
    data = simulate(dipole, 10)
    nw, ip = make_estimator("ti-newton").fit(data), make_estimator("ti-casadi").fit(data)
    pure = make_estimator("ti-newton", {"gauss_newton_steps": 0}).fit(data)
    assert nw.success and ip.success
    assert nw.cost == pytest.approx(ip.cost, rel=1e-9)
    assert pure.cost > 1.01 * ip.cost  # the other basin, as measured
