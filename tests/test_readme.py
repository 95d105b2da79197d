"""The README's promises that code can check: its estimator table is the registry's."""

from magbench.estimators import REGISTRY, estimator_table, resolve
from magbench.testing import ROOT


def test_readme_estimator_table_is_the_registry():
    text = (ROOT / "README.md").read_text()
    start = text.index("<!-- estimator-table")
    body = text[text.index("\n", start) + 1:text.index("<!-- /estimator-table -->")].strip()
    assert body == estimator_table(), "README's estimator table is stale: paste estimator_table() in"


def test_every_registered_estimator_declares_what_it_runs_and_uses():
    for name in REGISTRY:
        cls = resolve(name)
        assert cls.name == name
        for attr in ("model_summary", "algorithm", "library"):
            assert getattr(cls, attr) != "not declared", (name, attr)
        assert cls.uses is not None and all(isinstance(u, str) and u for u in cls.uses), name
    # The solver each TI name promises: CasADi/IPOPT, SciPy's MINPACK, magbench's Newton.
    assert "IPOPT" in resolve("ti-casadi").library and "SciPy" in resolve("ti-scipy").library
    assert "magbench" in resolve("ti-newton").library
