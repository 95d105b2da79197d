"""Speed, side by side in one process: `pytest benchmarks/ --benchmark-only`.

Every estimator on dipole.yaml (N = 1080), and the scaling with N of ti-casadi, VMF and
ml-joint under random attitudes. Solvers are built before timing (a cached build is what every
later trial of the same size gets); `build_s` is reported by the runner separately. Set
MAGBENCH_BENCH_1E6=1 to add N = 10^6 for TI (simulating it needs ~1 GB) and N = 10^5 for
ml-joint (~12 s a fit).
"""

import os

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from magbench.estimators import make_estimator
from magbench.io.estimator_spec import parse_estimator_list

from .conftest import random_data, rounds_for

AT_1080 = ["vmf", "ti-scipy", "ti-scipy[jac=2-point]", "ti-newton", "ti-sym", "ti-full", "ml-joint",
           "ti-sym[solver=lm]", "ti-casadi", "ti-casadi[hessian=exact]",
           "ti-casadi[formulation=samples]", "ti-casadi[formulation=samples,jit=true]",
           "ti-casadi[formulation=samples,hessian=exact,jit=true]"]


@pytest.mark.parametrize("label", AT_1080)
def test_fit_dipole_1080(benchmark, dipole_data, label):
    (spec,) = parse_estimator_list(label)
    est = make_estimator(spec.name, spec.options)
    est.fit(dipole_data)  # build and cache
    benchmark.group = "dipole.yaml, N = 1080"
    benchmark.extra_info["label"] = label
    slow = "2-point" in label or label == "ti-scipy"
    rounds = 3 if slow else rounds_for(est.fit, dipole_data)
    res = benchmark.pedantic(est.fit, args=(dipole_data,), rounds=rounds, warmup_rounds=1, iterations=1)
    benchmark.extra_info.update(status=res.status, iterations=res.iterations)
    if "kernel" in res.extra:  # ml-joint: the compiled kernel ('c') or the numpy code
        benchmark.extra_info["kernel"] = res.extra["kernel"]


@pytest.mark.parametrize("label", ["ti-newton", "ti-sym"])
def test_solve_phase_dipole_1080(benchmark, dipole_data, label):
    """The solve phase alone (Estimator.solve after prepare: the moments built once, outside
    the timing): issue 30's target for ti-newton is <= 1 ms (its whole fit <= 2 ms)."""
    est = make_estimator(label).prepare(dipole_data)
    est.solve()
    benchmark.group = "solve phase, dipole.yaml, N = 1080"
    benchmark.extra_info["label"] = label
    res = benchmark.pedantic(est.solve, rounds=rounds_for(est.solve), warmup_rounds=1, iterations=1)
    benchmark.extra_info.update(status=res.status, iterations=res.iterations)


SIZES = [1_000, 10_000, 100_000] + ([1_000_000] if os.environ.get("MAGBENCH_BENCH_1E6") else [])


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("label", ["ti-newton", "ti-casadi", "ti-casadi[formulation=samples,jit=true]",
                                   "vmf"])
def test_scaling_random(benchmark, n, label):
    if n >= 1_000_000 and "formulation=samples" in label:
        pytest.skip("the sample form took 140 s at N = 10^6 (2026-12-13); its linear growth shows to 10^5")
    (spec,) = parse_estimator_list(label)
    data = random_data(n)
    est = make_estimator(spec.name, spec.options)
    est.fit(data)
    benchmark.group = f"scaling, {label}"
    benchmark.extra_info["label"] = label
    benchmark.extra_info["n"] = n
    # Rounds: enough that one burst of this shared machine does not move the median.
    res = benchmark.pedantic(est.fit, args=(data,), rounds=3 if n >= 100_000 else 10, iterations=1)
    benchmark.extra_info.update(status=res.status, iterations=res.iterations)


ML_SIZES = ([1_000, 10_000] + ([100_000] if os.environ.get("MAGBENCH_BENCH_1E6") else [])
            + ([1_000_000] if os.environ.get("MAGBENCH_BENCH_ML_1E6") else []))  # 10^6: ~3 min, ~2 GB


@pytest.mark.parametrize("n", ML_SIZES)
def test_scaling_ml_joint(benchmark, n):
    """ml-joint (3 N + 71 unknowns) under random attitudes; N = 10^5 with MAGBENCH_BENCH_1E6."""
    data = random_data(n)
    est = make_estimator("ml-joint")
    benchmark.group = "scaling, ml-joint"
    benchmark.extra_info["label"] = "ml-joint"
    benchmark.extra_info["n"] = n
    # One BLAS thread, as the runner's serial loop and each of its workers (docs/design-notes.md,
    # 'Threads: BLAS or workers'); blas_threads says what the fit ran with.
    with threadpool_limits(limits=1, user_api="blas"):
        benchmark.extra_info["blas_threads"] = max(
            [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"], default=0)
        # Three rounds at 10^5 (~12 s each): one round's median moved 1.15x between runs.
        rounds = {1_000: 10, 10_000: 5, 1_000_000: 1}.get(n, 3)
        res = benchmark.pedantic(est.fit, args=(data,), rounds=rounds, iterations=1)
    # from ml_joint.COARSE_MIN_SAMPLES the fit starts from coarse levels: (samples, iterations) each
    benchmark.extra_info.update(status=res.status, iterations=res.iterations,
                                coarse_levels=res.extra["coarse_levels"], kernel=res.extra["kernel"])


@pytest.mark.parametrize("label", ["sphere-fit", "attitude-fit", "scalar-fit", "sphere-fit[model=scale-offset]"])
def test_fit_one_sensor_1080(benchmark, label):
    """Per-sensor estimators on sensor-random.yaml's first seed (one sensor, N = 1080)."""
    from magbench.bench.testing import SCENARIOS
    from magbench.io import scenario
    from magbench.sim.simulate import simulate

    scn = scenario.load(SCENARIOS / "sensor-random.yaml")
    data = simulate(scn, scn.seed)
    (spec,) = parse_estimator_list(label)
    est = make_estimator(spec.name, spec.options)
    est.fit(data)  # build and cache
    benchmark.group = "sensor-random.yaml, one sensor, N = 1080"
    benchmark.extra_info["label"] = label
    res = benchmark.pedantic(est.fit, args=(data,), rounds=rounds_for(est.fit, data), warmup_rounds=1, iterations=1)
    benchmark.extra_info.update(status=res.status, iterations=res.iterations)


@pytest.mark.parametrize("label", ["sphere-fit", "gyro-fit"])
def test_fit_vehicle_6000(benchmark, label):
    """The single-sensor fits on vehicle.yaml's first seed (N = 6000, a band of the sphere at
    2 % noise): issue 30's targets sphere-fit <= 20 ms, gyro-fit <= 0.2 s (MAGYC's Fang fit
    0.015 s, MAGYC-NLS 0.23 s on data of this size)."""
    from magbench.bench.testing import SCENARIOS
    from magbench.io import scenario
    from magbench.sim.simulate import simulate

    scn = scenario.load(SCENARIOS / "vehicle.yaml")
    data = simulate(scn, scn.seed)
    est = make_estimator(label)
    est.fit(data)  # the compiled and cached pieces, as every later trial gets them
    benchmark.group = "vehicle.yaml, one sensor, N = 6000"
    benchmark.extra_info["label"] = label
    res = benchmark.pedantic(est.fit, args=(data,), rounds=rounds_for(est.fit, data), warmup_rounds=1, iterations=1)
    benchmark.extra_info.update(status=res.status, iterations=res.iterations)
