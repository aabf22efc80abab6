"""The plugin registry: built-ins through the public hooks, third parties by entry points."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import pytest

import hiercorr
from hiercorr import hookimpl
from hiercorr.errors import ConfigError, DuplicatePluginError, PluginError, UnknownPluginError
from hiercorr.hookspecs import HOOK_KINDS
from hiercorr.registry import BUILTIN_MODULES, DISABLE_ENV, make_plugin_manager, make_registry

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True, kw_only=True)
class EveryVertex:
    """Test detector: the first vertices.

    Parameters
    ----------
    n_points : int
        How many.
    """

    name: ClassVar[str] = "first_vertices"
    n_points: int = 5

    def detect(self, mesh):  # pragma: no cover - not run here
        raise NotImplementedError


class OnePlugin:
    @hookimpl
    def hiercorr_register_keypoint_detectors(self, register):
        register(EveryVertex)


class SameNamePlugin:
    @hookimpl
    def hiercorr_register_keypoint_detectors(self, register):
        register(type("Other", (), {"name": "first_vertices", "detect": lambda self, mesh: None}))


class MisspeltPlugin:
    @hookimpl
    def hiercorr_register_keypoint_detector(self, register):  # no "s": not a hook
        register(EveryVertex)


def only(*extra):
    return make_registry(entry_points=False, blocked=BUILTIN_MODULES, extra=extra)


def test_every_kind_has_a_hook_and_builtins_cover_each_kind():
    reg = make_registry(entry_points=False)
    assert set(reg.kinds) == set(HOOK_KINDS)
    for kind in reg.kinds:
        assert reg.available(kind), f"no built-in {kind}"


def test_builtins_register_through_the_public_hooks():
    pm = make_plugin_manager(entry_points=False)
    names = {pm.get_name(p) for p in pm.get_plugins()}
    assert names == set(BUILTIN_MODULES)
    reg = make_registry(entry_points=False)
    assert reg.get("keypoint_detector", "harris3d").distribution == "hiercorr"
    assert reg.get("keypoint_detector", "harris3d").version == hiercorr.__version__


def test_extra_plugin_is_found_with_its_parameters():
    reg = only(OnePlugin())
    info = reg.get("keypoint_detector", "first_vertices")
    assert info.cls is EveryVertex
    params = info.parameters()
    assert [p.name for p in params] == ["n_points"]
    assert params[0].default == 5 and params[0].doc == "How many."
    assert reg.create("keypoint_detector", "first_vertices", {"n_points": 3}).n_points == 3


def test_duplicate_name_names_both_sources():
    with pytest.raises(DuplicatePluginError) as err:
        only(OnePlugin(), SameNamePlugin())
    msg = str(err.value)
    assert "first_vertices" in msg and "OnePlugin" in msg and "SameNamePlugin" in msg


def test_unknown_name_lists_available():
    reg = only(OnePlugin())
    with pytest.raises(UnknownPluginError) as err:
        reg.get("keypoint_detector", "harris9d")
    assert "harris9d" in str(err.value) and "first_vertices" in str(err.value)
    assert isinstance(err.value, ConfigError)


def test_unknown_parameter_lists_valid_ones():
    reg = only(OnePlugin())
    with pytest.raises(ConfigError, match=r"n_point.*valid parameters: \['n_points'\]"):
        reg.create("keypoint_detector", "first_vertices", {"n_point": 3})


def test_unknown_kind_is_an_error():
    with pytest.raises(ConfigError, match="unknown plugin kind"):
        only().available("keypoint_detectors")


def test_misspelt_hook_is_caught():
    with pytest.raises(PluginError, match="hiercorr_register_keypoint_detector"):
        only(MisspeltPlugin())


def test_registering_a_non_class_is_an_error():
    class Bad:
        @hookimpl
        def hiercorr_register_descriptors(self, register):
            register("hks")

    with pytest.raises(PluginError, match="expected a class"):
        only(Bad())


def test_blocked_builtin_is_left_out():
    reg = make_registry(entry_points=False, blocked=["hiercorr.plugins.iss"])
    assert "iss" not in reg.available("keypoint_detector")
    assert "harris3d" in reg.available("keypoint_detector")


def test_disable_by_environment(monkeypatch):
    monkeypatch.setenv(DISABLE_ENV, "hiercorr.plugins.iss, hiercorr.plugins.solver_game")
    reg = make_registry(entry_points=False)
    assert "iss" not in reg.available("keypoint_detector")
    assert "game" not in reg.available("iqp_solver")


def test_registering_a_class_without_its_method_is_an_error():
    @dataclass(frozen=True, kw_only=True)
    class NoDetect:
        """Has a name but no detect method."""

        name: ClassVar[str] = "no_detect"

    class Plugin:
        @hookimpl
        def hiercorr_register_keypoint_detectors(self, register):
            register(NoDetect)

    with pytest.raises(PluginError, match="no method 'detect'"):
        only(Plugin())


@pytest.mark.parametrize("name", ["iss", "keypoint_detector:iss", "hiercorr.plugins.iss"])
def test_disable_by_plugin_name_or_source(name):
    reg = make_registry(entry_points=False, blocked=[name])
    assert "iss" not in reg.available("keypoint_detector")
    assert "harris3d" in reg.available("keypoint_detector")
    assert "hks" in reg.available("descriptor")


@pytest.mark.parametrize("name", ["isss", "hiercorr.plugins.isss", "keypoint_detector:hks"])
def test_disabling_an_unknown_name_fails_loudly(name):
    with pytest.raises(ConfigError, match="cannot disable"):
        make_registry(entry_points=False, blocked=[name])


def test_disable_by_name_in_the_environment(monkeypatch):
    monkeypatch.setenv(DISABLE_ENV, "iss,game")
    reg = make_registry(entry_points=False)
    assert "iss" not in reg.available("keypoint_detector")
    assert "game" not in reg.available("iqp_solver")


def test_pipeline_config_disable_applies_to_a_given_registry():
    from hiercorr import Pipeline

    reg = make_registry(entry_points=False)
    pipe = Pipeline({"plugins": {"disable": ["iss"]}}, registry=reg)
    assert "iss" not in pipe.registry.available("keypoint_detector")
    assert "iss" in reg.available("keypoint_detector")  # the caller's registry is unchanged
    with pytest.raises(UnknownPluginError, match="iss"):
        Pipeline({"plugins": {"disable": ["iss"]}, "keypoints": "iss"}, registry=reg)
    with pytest.raises(ConfigError, match="cannot disable"):
        Pipeline({"plugins": {"disable": ["no_such_plugin"]}})


def test_managers_share_no_state():
    a = only(OnePlugin())
    b = only()
    assert "first_vertices" in a.available("keypoint_detector")
    assert "first_vertices" not in b.available("keypoint_detector")


def test_import_loads_no_plugin():
    code = "import sys, hiercorr; print(any(m.startswith('hiercorr.plugins.') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _fake_distribution(root: Path, name: str, module: str, source: str) -> None:
    """A distribution on sys.path with one entry point in the group 'hiercorr'."""
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{name}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[hiercorr]\n{name} = {module}\n")


def test_broken_third_party_plugin_is_reported_and_others_load(tmp_path, monkeypatch):
    _fake_distribution(tmp_path, "broken-plugin", "hc_broken_plugin", "raise ImportError('no module named zzz')\n")
    _fake_distribution(tmp_path, "good-plugin", "hc_good_plugin", '''
        from hiercorr import hookimpl
        class Good:
            name = "good_detector"
            def detect(self, mesh): ...
        @hookimpl
        def hiercorr_register_keypoint_detectors(register):
            register(Good)
    ''')
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = make_registry(entry_points=True)
    assert "good_detector" in reg.available("keypoint_detector")
    info = reg.get("keypoint_detector", "good_detector")
    assert (info.distribution, info.version) == ("good-plugin", "1.0")
    failures = dict(reg.load_failures)
    assert "broken-plugin" in failures and "no module named zzz" in failures["broken-plugin"]
    # and it can be disabled by name
    monkeypatch.setenv(DISABLE_ENV, "good-plugin")
    reg2 = make_registry(entry_points=True)
    assert "good_detector" not in reg2.available("keypoint_detector")
