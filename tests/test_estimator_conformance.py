"""One conformance suite for every registered estimator and the example plug-in: the public
magbench.testing.check_estimator (as scikit-learn's), which a plug-in's own CI runs too. The
data and tolerances are documented there; the tests below check that it catches what it must."""

import numpy as np
import pytest

from magbench.estimators import REGISTRY
from magbench.estimators.vmf import VMF
from magbench.testing import check_estimator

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
    def _fit(self, data, d13, d24):
        res = super()._fit(data, d13, d24)
        res.params.E13[:] += 1.0  # nT
        return res


class Unstable(_Declared):
    def _fit(self, data, d13, d24):
        res = super()._fit(data, d13, d24)
        res.params.E13[:] += np.random.default_rng().normal(size=3) * 1e-12
        return res


class NoSampleCheck(_Declared):
    def check_data(self, data):
        from magbench.array import pair_baselines

        return pair_baselines(data.positions)


class WrongType(_Declared):
    def _fit(self, data, d13, d24):
        res = super()._fit(data, d13, d24)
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
])
def test_check_estimator_fails_with_a_clear_message(cls, message):
    with pytest.raises(AssertionError, match=message):
        check_estimator(cls)


def test_check_estimator_imports_no_test_framework():
    import subprocess
    import sys

    code = "import sys, magbench.testing; assert 'pytest' not in sys.modules, 'pytest imported'"
    subprocess.run([sys.executable, "-c", code], check=True)

