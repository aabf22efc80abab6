"""Pipeline configuration: defaults, TOML, and errors that list the valid choices."""

from __future__ import annotations

import pytest

from hiercorr.config import CORE_DEFAULTS, DEFAULT_PLUGINS, PLUGIN_STAGES, config_digest, resolve_config
from hiercorr.errors import ConfigError, UnknownPluginError
from hiercorr.registry import make_registry


@pytest.fixture(scope="module")
def registry():
    return make_registry(entry_points=False)


def test_defaults_are_the_papers_choices(registry):
    cfg = resolve_config(None, registry)
    assert set(cfg) == set(PLUGIN_STAGES) | set(CORE_DEFAULTS)
    for stage, name in DEFAULT_PLUGINS.items():
        assert cfg[stage]["use"] == name
    assert cfg["preprocess"]["target_vertices"] == 10000  # Section 5.1
    assert cfg["keypoints"]["n_points"] == 100            # Section 5.1
    assert cfg["tree"]["leaf_area"] == 0.1                # Algorithm 1, line 3


def test_every_parameter_is_spelt_out(registry):
    cfg = resolve_config({"keypoints": {"use": "harris3d"}}, registry)
    info = registry.get("keypoint_detector", "harris3d")
    assert set(cfg["keypoints"]) == {"use", *info.defaults()}


def test_user_values_override_defaults(registry):
    cfg = resolve_config({"keypoints": {"n_points": 50}, "solver": "exact",
                          "preprocess": {"target_vertices": 5000}}, registry)
    assert cfg["keypoints"]["n_points"] == 50
    assert cfg["solver"]["use"] == "exact"
    assert cfg["preprocess"]["target_vertices"] == 5000


def test_the_input_dict_is_not_modified(registry):
    user = {"keypoints": {"use": "harris3d", "n_points": 50}}
    resolve_config(user, registry)
    assert user == {"keypoints": {"use": "harris3d", "n_points": 50}}


def test_unknown_section_lists_sections(registry):
    with pytest.raises(ConfigError, match=r"unknown config section\(s\) \['keypoint'\].*'keypoints'"):
        resolve_config({"keypoint": {}}, registry)


def test_unknown_plugin_lists_available(registry):
    with pytest.raises(UnknownPluginError, match=r"'harris4d'.*available: \[.*'harris3d'"):
        resolve_config({"keypoints": {"use": "harris4d"}}, registry)


def test_unknown_parameter_lists_valid(registry):
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) \['npoints'\].*n_points"):
        resolve_config({"keypoints": {"npoints": 3}}, registry)


def test_unknown_core_setting_lists_valid(registry):
    with pytest.raises(ConfigError, match=r"\['target_vertex'\].*target_vertices"):
        resolve_config({"preprocess": {"target_vertex": 3}}, registry)


@pytest.mark.parametrize("section, values, message", [
    ("preprocess", {"target_vertices": -5}, "'target_vertices' parameter of \\[preprocess\\] must be an int"),
    ("preprocess", {"clean": "yes"}, "must be a bool"),
    ("preprocess", {"area_smoothing": -1}, "'area_smoothing' parameter of \\[preprocess\\] must be an int"),
    ("spectrum", {"n_eigenpairs": 1.5}, "n_eigenpairs"),
    ("density", {"cutoff": -1.0}, "cutoff"),
    ("tree", {"leaf_area": 1.5}, "leaf_area"),
    ("plugins", {"disable": "iss"}, "list of plugin names"),
])
def test_bad_core_values(registry, section, values, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config({section: values}, registry)


def test_bad_plugin_value_uses_the_plugins_message(registry):
    with pytest.raises(ConfigError, match=r"The 'n_points' parameter of harris3d must be an int in \[1, inf\)"):
        resolve_config({"keypoints": {"n_points": 0}}, registry)


def test_section_of_wrong_type(registry):
    with pytest.raises(ConfigError, match="must be a table"):
        resolve_config({"spectrum": 5}, registry)
    with pytest.raises(ConfigError, match="must be a table or a plugin name"):
        resolve_config({"solver": 5}, registry)


def test_toml_file(registry, tmp_path):
    path = tmp_path / "cfg.toml"
    path.write_text('[keypoints]\nuse = "harris3d"\nn_points = 80\n\n[solver]\nuse = "lap"\n')
    cfg = resolve_config(path, registry)
    assert cfg["keypoints"]["n_points"] == 80 and cfg["solver"]["use"] == "lap"


def test_bad_toml_files(registry, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[keypoints\nuse = ")
    with pytest.raises(ConfigError, match="not valid TOML"):
        resolve_config(bad, registry)
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_config(tmp_path / "missing.toml", registry)
    with pytest.raises(ConfigError, match="is a folder"):
        resolve_config(tmp_path, registry)
    with pytest.raises(ConfigError, match="dict or a path"):
        resolve_config(42, registry)  # type: ignore[arg-type]


def test_digest_covers_preparation_only(registry):
    base = resolve_config(None, registry)
    other_solver = resolve_config({"solver": "exact"}, registry)
    other_points = resolve_config({"keypoints": {"n_points": 50}}, registry)
    assert config_digest(base) == config_digest(other_solver)
    assert config_digest(base) != config_digest(other_points)
