"""The example third-party package under docs/examples/, pip-installed for real into a
throw-away folder (``pip install --target``) that only these tests' subprocesses see on their
``PYTHONPATH``: the developer's environment is never changed."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "docs" / "examples" / "hiercorr-fps"
PLUGINS_COMMAND = "from hiercorr.cli.commands import main; raise SystemExit(main(['plugins']))"


def _pip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pip", "--disable-pip-version-check", *args],
                          capture_output=True, text=True)


@pytest.fixture(scope="module")
def installed_example(tmp_path_factory):
    """An environment (for subprocesses) in which the example package is installed."""
    target = tmp_path_factory.mktemp("site")
    local_build = importlib.util.find_spec("setuptools") is not None
    isolation = ["--no-build-isolation"] if local_build else []
    done = _pip("install", "--no-deps", "--target", str(target), *isolation, str(EXAMPLE))
    if done.returncode != 0:
        pytest.fail(f"pip could not install the example plugin:\n{done.stdout}\n{done.stderr}")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(target), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def test_the_example_is_not_in_this_environment(installed_example):
    assert importlib.util.find_spec("hiercorr_fps") is None


def test_plugins_command_lists_the_example_with_its_distribution(installed_example):
    out = subprocess.run([sys.executable, "-c", PLUGINS_COMMAND], capture_output=True, text=True,
                         env=installed_example)
    assert out.returncode == 0, out.stderr
    line = next(ln for ln in out.stdout.splitlines() if " fps " in f" {ln} ")
    assert "keypoint_detector" in line and "hiercorr-fps 0.2.0" in line


def test_example_is_selected_by_config_and_runs(installed_example, tmp_path):
    code = """
import numpy as np
from hiercorr.pipeline import Pipeline
from hiercorr.bench.demo import demo_pair
pipe = Pipeline({"keypoints": {"use": "fps", "n_points": 60}})
shape = pipe.prepare(demo_pair().target)
print(shape.n_detected, len(shape.keypoints), pipe.plugin_versions["keypoints:fps"])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=installed_example)
    assert out.returncode == 0, out.stderr
    n_detected, n_kept, *version = out.stdout.split()
    assert int(n_detected) == 60 and 4 <= int(n_kept) <= 60
    assert version == ["hiercorr-fps", "0.2.0"]


def test_example_parameters_are_validated(installed_example):
    code = """
from hiercorr.pipeline import Pipeline
from hiercorr.errors import ConfigError
try:
    Pipeline({"keypoints": {"use": "fps", "n_points": -3}})
except ConfigError as exc:
    print(exc)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=installed_example)
    assert "The 'n_points' parameter of fps must be an int in [1, inf). Got -3 instead." in out.stdout
