"""The conformance checks run over every registered plugin of every kind (built-ins here;
third parties run the same :func:`hiercorr.conformance.check_plugin` on theirs)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from hiercorr.conformance import ConformanceError, check_plugin
from hiercorr.hookspecs import KINDS
from hiercorr.registry import make_registry
from hiercorr.results import Keypoints

REGISTRY = make_registry(entry_points=False)
PLUGINS = [(info.kind, info.name, info.cls) for info in REGISTRY.all()]


def test_every_kind_has_a_builtin() -> None:
    assert {kind for kind, _, _ in PLUGINS} == set(KINDS)


@pytest.mark.parametrize(("kind", "name", "cls"), PLUGINS, ids=[f"{k}:{n}" for k, n, _ in PLUGINS])
def test_plugin_conforms(kind: str, name: str, cls: type) -> None:
    behaviour = not (kind == "executor" and name == "dask")  # a local cluster: tests/test_batch.py
    check_plugin(kind, cls, behaviour=behaviour)


def test_check_plugin_catches_a_broken_detector() -> None:
    @dataclass(frozen=True, kw_only=True)
    class OutOfRange:
        """Returns a vertex id the mesh does not have."""

        name: ClassVar[str] = "out_of_range"

        def detect(self, mesh):  # type: ignore[no-untyped-def]
            return Keypoints(np.array([0, 10**6]), np.array([1.0, 1.0]))

    with pytest.raises(ConformanceError, match="outside"):
        check_plugin("keypoint_detector", OutOfRange)
