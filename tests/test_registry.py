"""The degrader registry: entry points built directly, broken / duplicate / non-Degrader
plugins, unknown names, laziness and caching, and the built-ins declared in our own
pyproject.toml."""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
import textwrap
import warnings

import pytest

import s3rr_gym.degraders as degraders
from s3rr_gym import UnknownDegraderError
from s3rr_gym.degraders import DegraderRegistry, DemoReductionDegrader
from s3rr_gym.degraders.registry import GROUP

BUILTINS = {
    "noise": "s3rr_gym.degraders.noise:NoiseDegrader",
    "demo_reduction": "s3rr_gym.degraders.demo_reduction:DemoReductionDegrader",
    "model_capacity": "s3rr_gym.degraders.model_capacity:ModelCapacityDegrader",
    "weight_sparsity": "s3rr_gym.degraders.weight_sparsity:WeightSparsityDegrader",
}


def ep(name: str, value: str) -> importlib.metadata.EntryPoint:
    return importlib.metadata.EntryPoint(name=name, value=value, group=GROUP)


def test_builtins_are_declared_as_entry_points_of_our_distribution():
    installed = {e.name: e.value for e in importlib.metadata.entry_points(group=GROUP)}
    for name, value in BUILTINS.items():
        assert installed.get(name) == value
    assert set(BUILTINS) <= set(degraders.available())
    assert all(degraders.describe()[n] for n in BUILTINS)  # a one-line description each


def test_get_passes_keyword_arguments():
    deg = degraders.get("demo_reduction", counts=(1, 2))
    assert isinstance(deg, DemoReductionDegrader) and deg.counts == (2, 1)


def test_a_broken_plugin_warns_and_is_skipped():
    reg = DegraderRegistry([
        ep("broken", "s3rr_no_such_module_xyz:Thing"),
        ep("noise", BUILTINS["noise"]),
        ep("typo", "s3rr_gym.degraders.noise:NoSuchClass"),
    ])
    with pytest.warns(RuntimeWarning) as record:
        assert reg.available() == ("noise",)
    messages = " ".join(str(w.message) for w in record)
    assert "'broken'" in messages and "'typo'" in messages and "skipped" in messages


def test_a_plugin_that_is_not_a_degrader_warns_and_is_skipped():
    reg = DegraderRegistry([ep("int", "builtins:int"), ep("noise", BUILTINS["noise"])])
    with pytest.warns(RuntimeWarning, match="not a Degrader"):
        assert reg.available() == ("noise",)


def test_a_duplicate_name_warns_and_the_first_wins():
    reg = DegraderRegistry([
        ep("dup", BUILTINS["demo_reduction"]),
        ep("dup", BUILTINS["model_capacity"]),
    ])
    with pytest.warns(RuntimeWarning, match="registered twice"):
        cls = reg.get_class("dup")
    assert cls is DemoReductionDegrader


def test_the_same_entry_point_seen_twice_is_not_a_conflict():
    reg = DegraderRegistry([ep("noise", BUILTINS["noise"]), ep("noise", BUILTINS["noise"])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert reg.available() == ("noise",)


def test_an_unknown_name_lists_the_available_ones():
    reg = DegraderRegistry([ep("noise", BUILTINS["noise"]), ep("demo_reduction", BUILTINS["demo_reduction"])])
    with pytest.raises(UnknownDegraderError, match="unknown degrader 'nosie'; available: demo_reduction, noise"):
        reg.get("nosie")
    with pytest.raises(ValueError):  # also a ValueError
        degraders.get("nosie")
    with pytest.raises(UnknownDegraderError, match="available: .*weight_sparsity"):
        degraders.resolve(42)


def test_loading_is_lazy_and_cached(tmp_path, monkeypatch):
    module = tmp_path / "s3rr_lazy_plugin_mod.py"
    module.write_text(textwrap.dedent("""
        from s3rr_gym.degraders.noise import NoiseDegrader

        class LazyDegrader(NoiseDegrader):
            name = "lazy"
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = DegraderRegistry([ep("lazy", "s3rr_lazy_plugin_mod:LazyDegrader")])
    assert "s3rr_lazy_plugin_mod" not in sys.modules  # nothing loaded at construction
    assert reg.available() == ("lazy",)
    assert "s3rr_lazy_plugin_mod" in sys.modules
    # the plugin disappears: the cached class is still served, without a warning
    module.unlink()
    del sys.modules["s3rr_lazy_plugin_mod"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert reg.get("lazy").name == "lazy"
    assert "s3rr_lazy_plugin_mod" not in sys.modules  # not re-imported
    reg.clear_cache()  # re-reading the entry points now finds it broken
    with pytest.warns(RuntimeWarning, match="failed to load"):
        assert reg.available() == ()


def test_importing_the_package_loads_no_degrader_module():
    code = (
        "import sys, s3rr_gym, s3rr_gym.degraders; "
        "mods = [m for m in sys.modules if m.startswith('s3rr_gym.degraders.') "
        "and m.rsplit('.', 1)[1] not in ('base', 'registry')]; print(mods)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
