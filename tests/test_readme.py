"""The README's promises that code can check: its estimator and option tables are the registry's."""

from magbench.bench.testing import ROOT
from magbench.estimators import REGISTRY, estimator_table, option_table, resolve


def _generated(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index(f"<!-- {marker}")
    return text[text.index("\n", start) + 1:text.index(f"<!-- /{marker} -->")].strip()


def test_readme_estimator_table_is_the_registry():
    assert _generated("estimator-table") == estimator_table(), \
        "README's estimator table is stale: paste estimator_table() in"


def test_readme_option_table_is_the_declarations():
    assert _generated("option-table") == option_table(), "README's option table is stale: paste option_table() in"


def test_every_registered_estimator_declares_its_options_and_documents_them():
    for name in REGISTRY:
        cls = resolve(name)
        assert cls.options is not None, name
        doc = cls.__doc__
        assert doc.count("Parameters\n----------") == 1, name  # rendered once, no hand-written copy
        for o in cls.options:
            assert f"\n{o.name} : {o.type_text()}" in doc, (name, o.name)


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


def test_the_diagram_names_every_module_of_every_layer():
    """README's "What it does" diagram is the layout: each role package's modules appear in it
    (a module added or moved without the diagram following fails here)."""
    text = (ROOT / "README.md").read_text()
    diagram = text.split("## What it does", 1)[1].split("```", 2)[1]
    missing = [f"{p.parent.name}/{p.name}" for p in sorted((ROOT / "magbench").glob("*/*.py"))
               if p.name != "__init__.py" and p.name not in diagram]
    assert not missing, f"README's diagram lacks {missing}"
