"""The bundled scenarios and the standard suite (suite.yaml), shipped as the package data of
magbench.scenarios: pyproject.toml maps this folder to that package, so a wheel carries them and
magbench.bench.locations reads them with importlib.resources."""
