"""One conformance suite for every registered estimator and the example plug-in: the public
magbench.bench.testing.check_estimator (as scikit-learn's), which a plug-in's own CI runs too. The
data and tolerances are documented there; the tests below check that it catches what it must."""

import numpy as np
import pytest

from magbench.bench.testing import check_estimator
from magbench.estimators import REGISTRY, make_estimator, option_table
from magbench.estimators.options import Option
from magbench.estimators.vmf import VMF

PLUGIN = "examples.my_estimator:RobustVMF"
ALL = [*REGISTRY, PLUGIN]


@pytest.mark.parametrize("name", ALL)
def test_estimator_conforms(name):
    check_estimator(name)


def test_check_estimator_takes_a_class_an_instance_and_options():
    from examples.my_estimator import RobustVMF

    check_estimator(RobustVMF)
    check_estimator(RobustVMF(loss="huber"))
    check_estimator(f"{PLUGIN}[loss=cauchy,f_scale_nT=2]")


# ----------------------------------------------------------------------------- what it catches
class _Declared(VMF):
    name = "broken"


class PositionalOption(_Declared):
    def __init__(self, tol):
        self.tol = tol


class UnvalidatedChoice(_Declared):
    def __init__(self, method: str = "lstsq"):
        self.method = method


class Undeclared(VMF):
    name = "undeclared"
    uses = None


class Biased(_Declared):
    def _fit(self, data):
        res = super()._fit(data)
        res.params.E13[:] += 1.0  # nT
        return res


class Unstable(_Declared):
    def _fit(self, data):
        res = super()._fit(data)
        res.params.E13[:] += np.random.default_rng().normal(size=3) * 1e-12
        return res


class NoSampleCheck(_Declared):
    def check_data(self, data):
        from magbench.models.geometry import pair_baselines

        return pair_baselines(data.positions)


class UndeclaredDefault(_Declared):
    options = (Option("tol", float, 1e-6, "tolerance", gt=0),)

    def __init__(self, tol: float = 1e-9):
        self.tol = tol


class UndeclaredOption(_Declared):
    options = (Option("tol", float, 1e-6, "tolerance", gt=0),)

    def __init__(self, tol: float = 1e-6, method: str = "lstsq"):
        if method not in ("lstsq",):
            raise ValueError(f"method must be lstsq, got {method!r}")
        self.tol = tol
        self.method = method


class WrongType(_Declared):
    def _fit(self, data):
        res = super()._fit(data)
        res.iterations = 1.0
        return res


@pytest.mark.parametrize("cls, message", [
    (PositionalOption, "option 'tol' must be a keyword argument with a default"),
    (UnvalidatedChoice, r"UnvalidatedChoice\(method='no-such-value'\): raised nothing"),
    (Undeclared, "declare the class attribute.*uses"),
    (Biased, "truth not recovered.*err_E13"),
    (Unstable, "two fits of the same data differ"),
    (NoSampleCheck, "fit on 12 samples"),
    (WrongType, "iterations and nfev must be int"),
    (UndeclaredDefault, "option 'tol' is declared with default 1e-06, __init__ has 1e-09"),
    (UndeclaredOption, r"declared options \(tol\) are not the __init__ options \(tol, method\)"),
])
def test_check_estimator_fails_with_a_clear_message(cls, message):
    with pytest.raises(AssertionError, match=message):
        check_estimator(cls)


def test_check_estimator_imports_no_test_framework():
    import subprocess
    import sys

    code = "import sys, magbench.bench.testing; assert 'pytest' not in sys.modules, 'pytest imported'"
    subprocess.run([sys.executable, "-c", code], check=True)



# ----------------------------------------------------------------------------- declared options
class HandChecked(VMF):
    """A plug-in that declares no options (options = None): its own checks, none by the base."""

    name = "hand-checked"
    options = None

    def __init__(self, method: str = "lstsq", scale: float = 1.0):
        if method != "lstsq":
            raise ValueError(f"method must be 'lstsq', got {method!r}")
        self.method = method
        self.scale = scale


def test_a_plugin_without_declarations_keeps_working_unchecked():
    check_estimator(HandChecked)
    assert HandChecked(scale=-1).scale == -1  # not declared: not checked by the base class
    assert "Parameters" not in HandChecked.__doc__
    name = f"{__name__}:HandChecked"
    assert make_estimator(name, {"scale": "x"}).scale == "x"
    assert option_table([name]).splitlines()[2] == f"| `{name}` | not declared | | | | |"


@pytest.mark.parametrize("option, value, message", [
    (Option("max_time_offset_s", float, 0.2, "bound", unit="s", gt=0), 0,
     "max_time_offset_s must be a number > 0 s, got 0"),
    (Option("max_time_offset_s", float, 0.2, "bound", unit="s", gt=0), float("inf"),
     "max_time_offset_s must be a number > 0 s, got inf"),
    (Option("max_time_offset_s", float, 0.2, "bound", unit="s", gt=0), True,
     "max_time_offset_s must be a number > 0 s, got True"),
    (Option("field_nT", float, None, "F", unit="nT", gt=0, nullable=True), -5,
     "field_nT must be a number > 0 nT or None, got -5"),
    (Option("max_iter", int, 3, "iterations", ge=0), 2.5, "max_iter must be an integer >= 0, got 2.5"),
    (Option("max_iter", int, 3, "iterations", ge=0), None, "max_iter must be an integer >= 0, got None"),
    (Option("jac", str, "a", "Jacobian", allowed=("a", "2-point")), 3, "jac must be one of a, 2-point, got 3"),
    (Option("order", int, 3, "order", allowed=(1, 2, 3)), True, "order must be one of 1, 2, 3, got True"),
    (Option("flag", bool, True, "flag"), 1, "flag must be true or false, got 1"),
    (Option("ratio", float, 0.5, "ratio", ge=0, le=1), 1.5, "ratio must be a number >= 0 and <= 1, got 1.5"),
])
def test_option_check_says_what_a_value_must_be_in_one_line(option, value, message):
    with pytest.raises(ValueError) as info:
        option.check(value)
    assert str(info.value) == message


def test_option_check_returns_the_stored_type():
    assert Option("n", int, 1, "n", ge=1).check(1e4) == 10000 and type(Option("n", int, 1, "n").check(1e4)) is int
    assert type(Option("x", float, 1.0, "x").check(2)) is float
    assert Option("x", float, None, "x", nullable=True).check(None) is None
    assert Option("b", bool, True, "b").check(np.bool_(False)) is False


def test_declared_options_are_checked_on_construction_and_rendered_into_the_docstring():
    class Plugin(VMF):
        """A plug-in with declared options."""

        name = "plugin"
        options = (Option("n", int, 2, "how many", ge=1), Option("how", str, "a", "which way", allowed=("a", "b")))

        def __init__(self, n: int = 2, how: str = "a"):
            self.n, self.how = n, how

        def _check_option_combination(self):
            if self.n > 5 and self.how == "b":
                raise ValueError("how='b' needs n <= 5")

    assert Plugin(n=3.0).n == 3 and type(Plugin(n=3.0).n) is int
    for kwargs, words in (({"n": 0}, "n must be an integer >= 1, got 0"), ({"how": "c"}, "how must be one of a, b"),
                          ({"n": 6, "how": "b"}, "how='b' needs n <= 5")):
        with pytest.raises(ValueError, match=words):
            Plugin(**kwargs)
    assert Plugin.__doc__ == ("A plug-in with declared options.\n\nParameters\n----------\n"
                              "n : int >= 1, default 2\n    How many.\n"
                              "how : {'a', 'b'}, default 'a'\n    Which way.")

    class Child(Plugin):  # a subclass whose __init__ calls its parent's: checked as a whole, once
        options = (Option("n", int, 2, "how many", ge=1),)

        def __init__(self, n: int = 2):
            super().__init__(n=n, how="b")

    assert Child(n=4).how == "b"
    with pytest.raises(ValueError, match="how='b' needs n <= 5"):
        Child(n=6)


def test_every_shared_option_is_one_declaration():
    """init and gauge (ti-*), field_nT, max_nfev, time_offset, max_time_offset_s: one Option each,
    reused (its name, type, allowed values and bounds the same wherever it appears)."""
    from magbench.estimators import resolve

    seen = {}
    for name in REGISTRY:
        for o in resolve(name).options:
            key = (o.type, o.allowed, o.unit, o.gt, o.ge, o.lt, o.le, o.nullable)
            seen.setdefault(o.name, set()).add(key)
    for shared in ("init", "gauge", "field_nT", "max_nfev", "time_offset", "max_time_offset_s"):
        assert len(seen[shared]) == 1, (shared, seen[shared])
