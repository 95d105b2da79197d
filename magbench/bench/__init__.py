"""Running the benchmark: runner, trials, gate, suites, comparisons, provenance and conformance checks."""
