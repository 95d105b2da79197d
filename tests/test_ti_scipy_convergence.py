"""ti-scipy (SciPy's MINPACK Levenberg-Marquardt) reaches ti-newton's TI minimum on the paper's
simulation within SciPy's own evaluation budget (max_nfev=None: 100 n residual evaluations)."""

import inspect

import numpy as np
import pytest

from magbench.estimators.ti_newton import TINewton
from magbench.estimators.ti_scipy import TIScipy, preconditioner
from magbench.sim.simulate import simulate


def test_max_nfev_defaults_to_scipys_budget():
    assert inspect.signature(TIScipy).parameters["max_nfev"].default is None
    assert TIScipy().max_nfev is None


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_lm_converges_to_the_newton_minimum_on_dipole(dipole, seed):
    data = simulate(dipole, seed)
    ref = TINewton().fit(data)
    assert ref.status == "converged", ref.message
    res = TIScipy().fit(data)
    assert res.status == "converged", res.message
    # ~60-100 LM iterations on dipole.yaml (the paper's MATLAB LM: at most 91); the
    # unpreconditioned formulation needed 760-4400 on these seeds.
    assert res.iterations <= 150
    assert res.cost == pytest.approx(ref.cost, rel=1e-9)


def test_preconditioner_whitens_the_start_jacobian_and_survives_rank_deficiency():
    rng = np.random.default_rng(0)
    J0 = rng.standard_normal((200, 6)) @ np.diag([1e4, 1e3, 1.0, 30.0, 1.0, 5.0])
    J0[:, 4] += 0.999 * J0[:, 0] / 1e4  # nearly collinear columns
    P = preconditioner(J0)
    np.testing.assert_allclose((J0 @ P).T @ (J0 @ P), np.eye(6), atol=1e-5)
    J0[:, 2] = 0.0  # a direction the data do not see
    assert np.all(np.isfinite(preconditioner(J0)))
    assert np.all(np.isfinite(preconditioner(np.zeros((10, 3)))))
    # Whitening only some directions: the others are appended in their own units.
    W = np.eye(6)[:, :4]
    P = preconditioner(J0, W)
    assert P.shape == (6, 6) and abs(np.linalg.det(P)) > 0
