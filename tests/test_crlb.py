"""Cramér–Rao bounds (magbench/analysis/crlb.py): the gauge, exact scalings, and Monte Carlo where the
efficient estimator is known."""

import numpy as np
import pytest

from magbench.analysis import crlb
from magbench.bench.testing import SCENARIOS
from magbench.estimators import make_estimator
from magbench.io import scenario
from magbench.io.estimator_spec import parse_estimator_list
from magbench.models import full_model as fm
from magbench.sim.fields import Field, geomagnetic_of
from magbench.sim.simulate import simulate


def trial(name, seed=1):
    scn = scenario.load(SCENARIOS / f"{name}.yaml")
    return scn, simulate(scn, seed)


def test_bases_span_the_source_free_fields():
    G, H = fm.harmonic_basis(1), fm.harmonic_basis(2)
    assert np.allclose(G.reshape(5, 9) @ G.reshape(5, 9).T, np.eye(5))
    assert np.allclose([np.trace(g) for g in G], 0) and all(np.allclose(g, g.T) for g in G)
    assert np.allclose(H.reshape(7, 27) @ H.reshape(7, 27).T, np.eye(7))
    for h in H:  # fully symmetric, traceless on every pair
        assert np.allclose(h, h.transpose(1, 0, 2)) and np.allclose(h, h.transpose(0, 2, 1))
        assert np.allclose(np.einsum("iik->k", h), 0)


def test_taylor_expansion_reproduces_the_dipole_field_at_the_sensors():
    """b0 + G r + H[r, r]/2 against magpylib at 0.25 m from the centre of dipole.yaml: the
    remainder is third order, measured 0.22 nT at most here (the bound's model error, about
    twice the 0.1 nT noise); the first-order model misses by 3.3 nT."""
    scn, _ = trial("dipole")
    field = Field(geomagnetic_of(scn.field.geomagnetic), scn.field.sources)
    b0, coeffs = fm.taylor(field, np.zeros(3), 2)
    G, H = fm.field_tensors(coeffs, 2)
    r = np.array([[0.25, 0, 0], [0, 0.25, 0], [-0.25, 0, 0], [0, -0.25, 0], [0.15, 0.1, 0.15]])
    model = b0 + r @ G.T + 0.5 * np.einsum("ijk,nj,nk->ni", H, r, r)
    first = b0 + r @ G.T
    true = field.B(r)
    assert np.abs(model - true).max() < 0.3  # nT
    assert np.abs(first - true).max() > 10 * np.abs(model - true).max()  # the second order matters


@pytest.mark.parametrize("name, gauge", [("dipole", 3), ("dipole-random", 3), ("geomagnetic", 5)])
def test_gauge_is_the_null_space_the_physics_predicts(name, gauge):
    """Unknown attitudes: the world frame is unobservable (3 directions); in a uniform field the
    body frame too (3), less the rotation about b0, which each sample loses on its own (5 in
    all). Known attitudes: no gauge."""
    scn, data = trial(name)
    unknown = crlb.scenario_crlb(scn, data)
    known = crlb.scenario_crlb(scn, data, attitudes="known")
    assert unknown.n_global - unknown.rank == gauge
    assert known.rank == known.n_global == 71


def test_knowing_the_attitudes_can_only_tighten_the_bound():
    scn, data = trial("dipole")
    unknown, known = crlb.scenario_crlb(scn, data), crlb.scenario_crlb(scn, data, attitudes="known")
    for key in ("T13", "E13", "T24", "E24", "tensor"):
        assert getattr(known, key) <= getattr(unknown, key) * (1 + 1e-9), key


@pytest.mark.parametrize("attitudes", ["unknown", "known"])
def test_bound_scales_with_noise_and_sample_count(attitudes):
    """Fisher = J^T J / sigma^2: root bounds scale with sigma; every sample twice halves the
    variance of the global unknowns. Not the per-sample tensor with unknown attitudes: each
    copy of a sample brings its own unknown attitude, whose uncertainty does not average out."""
    scn, data = trial("dipole-random")
    field = Field(geomagnetic_of(scn.field.geomagnetic), scn.field.sources)
    b1 = crlb.full_crlb(data, field, np.zeros(3), 0.1, attitudes=attitudes)
    b2 = crlb.full_crlb(data, field, np.zeros(3), 0.2, attitudes=attitudes)
    idx = np.concatenate([np.arange(data.n_samples)] * 2)
    b3 = crlb.full_crlb(data.take(idx), field, np.zeros(3), 0.1, attitudes=attitudes)
    for key in ("T13", "E13", "T24", "E24", "tensor"):
        assert getattr(b2, key) == pytest.approx(2 * getattr(b1, key), rel=1e-6)
        if key != "tensor" or attitudes == "known":
            assert getattr(b3, key) == pytest.approx(getattr(b1, key) / np.sqrt(2), rel=1e-6), key
    if attitudes == "unknown":
        assert b3.tensor > 0.9 * b1.tensor


def test_vmf_reaches_the_bound_of_its_own_model_in_a_uniform_field():
    """Linear least squares in a uniform field is efficient (to first order in sigma/|B|) for
    the pair model m1 = T13 u + E13, m3 = u with u free: Monte Carlo over 200 seeds of
    geomagnetic.yaml. Measured efficiency 1.007 (T13) and 0.933 (E13), each with a Monte Carlo
    standard error of 3.4 % and 6.0 %; the test allows 4 standard errors."""
    scn = scenario.load(SCENARIOS / "geomagnetic.yaml")
    err2, bound = [], []
    for seed in range(200):
        data = simulate(scn, seed)
        res = make_estimator("vmf").fit(data)
        truth = data.truth.relative()
        u3 = data.truth.B_true[:, 2] @ data.truth.A[2].T + data.truth.o[2]  # the noise-free Mag3 readings
        C = crlb.pair_crlb(u3, truth.T13, scn.sensor_errors.noise_rms_nT)
        err2.append([np.sum((res.params.T13 - truth.T13) ** 2), np.sum((res.params.E13 - truth.E13) ** 2)])
        bound.append([np.trace(C[:9, :9]), np.trace(C[9:, 9:])])
    err2, bound = np.array(err2), np.array(bound)
    efficiency = bound.mean(axis=0) / err2.mean(axis=0)
    se = err2.std(axis=0) / err2.mean(axis=0) / np.sqrt(len(err2))
    assert np.all(np.abs(efficiency - 1) < 4 * se), (efficiency, se)


def test_runner_reports_the_bound_and_the_efficiency(tmp_path):
    from magbench.bench import runner
    from magbench.report import document

    scn = scenario.load(SCENARIOS / "dipole-random.yaml")
    r = runner.run(scn, seeds=2, estimators=parse_estimator_list("ti-sym"))
    t = r.trials
    assert (t.crlb_rank == 68).all() and (t.crlb_E13 > 0).all()
    assert (t.err_E13 > t.crlb_E13).all()  # an estimator cannot beat the bound by a factor 50 (measured ~70x above)
    tables, _ = document.render(r, 2)
    assert "## Efficiency against the Cramér–Rao bound" in tables and "| ti-sym |" in tables
