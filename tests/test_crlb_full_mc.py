"""Monte Carlo check of the full-model Cramér–Rao bound (magbench/analysis/crlb.py) against ml-joint, its
maximum-likelihood estimator, over 100 seeds of dipole.yaml with 30 samples per turn (N = 90).

ml-joint maximises the likelihood of the model the bound is computed for (every A_k, o_k, the
field to third order, unknown attitudes, |b0| known: the simulation's scalar channel), so to
first order in sigma it is unbiased and efficient: at every seed E[err^2] = CRLB^2, where
err^2 = ||estimate - truth||_F^2 sums the squares of the 9 (T) or 3 (E) components and CRLB^2
= trace Cov of the same block (array_trial.trial_crlb, the columns the report divides by).

Why N = 90. The fewer the samples, the larger the bound (it scales with 1/sqrt(N)) and so the
more the estimator's nonlinearity (bias of O(sigma^2), curvature) and the third-order Taylor
model's error (the bound's model: remainder far below the 0.1 nT noise at 0.25 m) could show;
fewer samples also make the test fast. ml-joint is efficient down to the fewest samples it
accepts (N > 71, its global unknowns): no larger N is needed. Measured, mean of err^2 / CRLB^2
+- its standard error, for T13, E13, T24, E24, model tensor; all fits converged:
  N = 90, seeds 1-100 (this test): 0.954 +- 0.051, 0.877 +- 0.072, 1.091 +- 0.068,
    1.038 +- 0.086, 0.997 +- 0.028 (eta 1.049, 1.140, 0.916, 0.963, 1.004);
  N = 72, seeds 1-100: 1.063 +- 0.057, 0.892 +- 0.072, 0.899 +- 0.047, 0.856 +- 0.078,
    0.987 +- 0.027 (the edge: within 2.1 SE);
  N = 180, seeds 0-99: 0.936 +- 0.050, 1.090 +- 0.096, 0.983 +- 0.052, 1.022 +- 0.089,
    0.994 +- 0.021.
Runtime ~50 s on the shared 2-core machine under load (two workers; ~0.3 s of CPU a seed:
simulation, bound and fit); no slow marker is defined in this project.
"""

import copy

import numpy as np

from magbench.analysis import stats
from magbench.bench import runner
from magbench.bench.testing import SCENARIOS
from magbench.io import scenario
from magbench.io.estimator_spec import parse_estimator_list

N_SEEDS = 100  # runner.run: seeds 1-100 (dipole.yaml's seed: 1)
SAMPLES_PER_TURN = 30  # three turns: N = 90
KEYS = ("T13", "E13", "T24", "E24", "tensor")
ERR = {"T13": "err_T13", "E13": "err_E13", "T24": "err_T24", "E24": "err_E24", "tensor": "tensor_rmse_model"}


def small_dipole():
    """dipole.yaml (the paper's field, errors and three axis turns) with fewer samples per turn."""
    base = scenario.load(SCENARIOS / "dipole.yaml")
    raw = copy.deepcopy(base.raw)
    raw["motion"]["samples_per_turn"] = SAMPLES_PER_TURN
    return scenario.from_dict(raw, file=f"dipole.yaml [samples_per_turn={SAMPLES_PER_TURN}]")


def efficiency_statistics(err2: np.ndarray, bound2: np.ndarray):
    """Per column (seeds along axis 0): mean and SE of the normalised ratio, eta and its SE.

    Normalised ratio r_s = err_s^2 / CRLB_s^2. At efficiency E[r_s] = 1 for every seed, however
    the bound varies between seeds; the seeds are independent, so by the central limit theorem
    mean(r) is normal about 1 with SE = sd(r) / sqrt(n) (sample sd, ddof 1). r_s is a weighted
    chi^2 of 9 (T) or 3 (E) components, sd ~ sqrt(2/9) and sqrt(2/3): the mean of 100 is near
    normal.

    The report's efficiency eta = mean(c) / mean(e), c = CRLB^2, e = err^2: by the delta method
    for a ratio of means, (se(eta) / eta)^2 = [var(e) / mean(e)^2 + var(c) / mean(c)^2
    - 2 cov(c, e) / (mean(c) mean(e))] / n; with the bound nearly constant over seeds this is
    se(eta) ~ eta sd(e) / (sqrt(n) mean(e)).
    """
    n = len(err2)
    r = err2 / bound2
    r_mean, r_se = r.mean(axis=0), r.std(axis=0, ddof=1) / np.sqrt(n)
    me, mc = err2.mean(axis=0), bound2.mean(axis=0)
    eta = mc / me
    cov = np.array([np.cov(bound2[:, j], err2[:, j]) for j in range(err2.shape[1])])  # (k, 2, 2), ddof 1
    rel_var = (cov[:, 1, 1] / me**2 + cov[:, 0, 0] / mc**2 - 2 * cov[:, 0, 1] / (mc * me)) / n
    return r_mean, r_se, eta, eta * np.sqrt(rel_var)


def test_ml_joint_reaches_the_full_bound_over_100_seeds():
    """|mean(err^2 / CRLB^2) - 1| <= 3 SE for T13, E13, T24, E24 and the model tensor, and the
    report's eta = mean(CRLB^2) / mean(err^2) within 3 of its (delta-method) SE of 1: the
    tolerances are the Monte Carlo statistics only. Through runner.run, so the columns checked
    are the report's (trial_crlb's bounds, metrics.evaluate's errors); two worker processes
    with one BLAS thread each (measured in-process, with two BLAS threads on the shared cores:
    150 s instead of 50 s)."""
    scn = small_dipole()
    t = runner.run(scn, seeds=N_SEEDS, estimators=parse_estimator_list("ml-joint"), jobs=2).trials
    assert len(t) == N_SEEDS and (t.n_samples == 3 * SAMPLES_PER_TURN).all()
    assert (t.status == "converged").all(), t.loc[t.status != "converged", ["seed", "message"]]
    assert (t.crlb_rank == 68).all()  # 71 less the world frame's gauge (unknown attitudes)
    err2 = t[[ERR[k] for k in KEYS]].to_numpy() ** 2
    bound2 = t[[f"crlb_{k}" for k in KEYS]].to_numpy() ** 2
    assert np.all(np.isfinite(err2)) and np.all(bound2 > 0)
    r_mean, r_se, eta, eta_se = efficiency_statistics(err2, bound2)
    table = {k: (round(float(m), 3), round(float(s), 3), round(float(e), 3), round(float(es), 3))
             for k, m, s, e, es in zip(KEYS, r_mean, r_se, eta, eta_se, strict=True)}  # ratio, its SE, eta, its SE
    assert np.all(np.abs(r_mean - 1) <= 3 * r_se), table
    assert np.all(np.abs(eta - 1) <= 3 * eta_se), table
    # The report's numbers (stats.efficiency) are these.
    for j in range(len(KEYS)):
        eta_j, se_j, n = stats.efficiency(np.sqrt(err2[:, j]), np.sqrt(bound2[:, j]))
        assert n == N_SEEDS and np.isclose(eta_j, eta[j], rtol=1e-12) and np.isclose(se_j, eta_se[j], rtol=1e-9)
