"""Documentation that must not drift from the code."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from hiercorr.hookspecs import HOOK_KINDS
from hiercorr.registry import make_registry

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location("gen", DOCS / "gen_plugin_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_plugin_reference_is_up_to_date():
    assert (DOCS / "plugins.md").read_text() == _generator().render(), \
        "docs/plugins.md is stale: run docs/gen_plugin_reference.py"


def test_every_plugin_parameter_is_documented():
    reg = make_registry(entry_points=False)
    missing = [f"{i.kind}:{i.name}.{p.name}" for i in reg.all() for p in i.parameters() if not p.doc]
    assert not missing, f"parameters without a numpydoc entry: {missing}"


def test_every_hook_is_in_the_plugin_authors_guide():
    guide = (DOCS / "plugin-authors.md").read_text()
    assert all(hook in guide for hook in HOOK_KINDS.values())


def _toml_blocks(text: str) -> list[str]:
    import re

    return re.findall(r"```toml\n(.*?)```", text, re.S)


def test_user_guide_config_example_is_the_defaults():
    import tomllib

    from hiercorr.config import resolve_config

    reg = make_registry(entry_points=False)
    defaults = resolve_config({}, reg)
    example = tomllib.loads(_toml_blocks((DOCS / "user-guide.md").read_text())[0])
    stale = [f"[{section}] {key} = {value!r} (default {defaults[section].get(key)!r})"
             for section, values in example.items() for key, value in values.items()
             if defaults[section].get(key) != value]
    assert not stale, f"docs/user-guide.md shows values that are not the defaults: {stale}"
    assert resolve_config(example, reg) == defaults
