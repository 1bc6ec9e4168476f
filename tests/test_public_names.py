"""``lfd``'s public names: each resolves, on first use, to the object of the module that defines it, and
``import lfd`` itself imports nothing else (so ``lfd --help`` and the data tools stay light)."""

import subprocess
import sys

import pytest

import lfd


def test_the_stable_systems_policies_and_models_are_public():
    from lfd.models.clf import CLFDM
    from lfd.models.files import load_model
    from lfd.models.stable import StableDS
    from lfd.models.tpgmm import TaskParameterizedMixture, TPGMMEstimator
    from lfd.pipeline.dynamics import fit_dynamics
    from lfd.policies.registry import POLICIES, make_policy

    expected = {
        "StableDS": StableDS,
        "CLFDM": CLFDM,
        "TPGMMEstimator": TPGMMEstimator,
        "TaskParameterizedMixture": TaskParameterizedMixture,
        "load_model": load_model,
        "fit_dynamics": fit_dynamics,
        "make_policy": make_policy,
        "TimeDrivenPolicy": POLICIES["time"],
        "StateDrivenPolicy": POLICIES["state"],
        "StablePolicy": POLICIES["stable"],
    }
    for name, obj in expected.items():
        assert getattr(lfd, name) is obj and name in lfd.__all__ and name in dir(lfd)


def test_every_public_name_resolves():
    for name in lfd.__all__:
        assert getattr(lfd, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'SEDS'"):
        _ = lfd.SEDS


def test_import_lfd_imports_nothing_heavy():
    heavy = ("lfd", "numpy", "scipy", "sklearn")
    code = f"import sys, lfd\nprint(' '.join(sorted(m for m in sys.modules if m.startswith({heavy!r}))))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["lfd"]
