"""The plugin contract of hiercorr: one register-callback hook per plugin kind.

A plugin module (built-in or third-party) implements any of these hooks with
:data:`hiercorr.hookimpl` and calls ``register`` once per plugin class it provides::

    from hiercorr import hookimpl

    @hookimpl
    def hiercorr_register_keypoint_detectors(register):
        register(FarthestPointDetector)

Every plugin class carries its registry name as the class attribute ``name`` and takes its
parameters as keyword-only constructor arguments with defaults (a frozen, keyword-only
dataclass is the easy way). What each kind's instances must do is written down as a
:class:`typing.Protocol` in :mod:`hiercorr.protocols`. Third-party packages expose their hook
module through the entry-point group ``hiercorr``.
"""

from __future__ import annotations

from typing import Callable

import pluggy

__all__ = ["hookspec", "hookimpl", "PROJECT", "HOOK_KINDS", "Register"]

PROJECT = "hiercorr"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

Register = Callable[[type], None]
"""The callback each hook receives: ``register(PluginClass)``."""


@hookspec
def hiercorr_register_keypoint_detectors(register: Register) -> None:
    """Register keypoint detectors: ``detect(mesh: Mesh) -> Keypoints``."""


@hookspec
def hiercorr_register_descriptors(register: Register) -> None:
    """Register point descriptors: ``compute(spectrum: Spectrum, points: (k,) int64) -> Descriptors``."""


@hookspec
def hiercorr_register_geodesic_solvers(register: Register) -> None:
    """Register geodesic solvers: ``distances(mesh: Mesh, sources: (s,) int64) -> (s, n) float64``."""


@hookspec
def hiercorr_register_clusterers(register: Register) -> None:
    """Register keypoint clusterers: ``cluster(distances: (k, k), area_ratio: float) -> list[(c,) int64]``."""


@hookspec
def hiercorr_register_iqp_solvers(register: Register) -> None:
    """Register IQP solvers: ``solve(problem: IQPProblem) -> IQPSolution``."""


@hookspec
def hiercorr_register_matchers(register: Register) -> None:
    """Register matchers: ``match(source: PreparedShape, target: PreparedShape, solver) -> KeypointMatches``."""


@hookspec
def hiercorr_register_executors(register: Register) -> None:
    """Register batch executors: ``map_unordered(func, items) -> iterator of (index, result)``."""


@hookspec
def hiercorr_register_refiners(register: Register) -> None:
    """Register refiners: ``refine(source: PreparedShape, target: PreparedShape, matches: KeypointMatches) -> (n_source_working,) int64 or None``."""


HOOK_KINDS: dict[str, str] = {
    "keypoint_detector": "hiercorr_register_keypoint_detectors",
    "descriptor": "hiercorr_register_descriptors",
    "geodesic_solver": "hiercorr_register_geodesic_solvers",
    "clusterer": "hiercorr_register_clusterers",
    "iqp_solver": "hiercorr_register_iqp_solvers",
    "matcher": "hiercorr_register_matchers",
    "executor": "hiercorr_register_executors",
    "refiner": "hiercorr_register_refiners",
}
"""Plugin kind -> the hook that registers plugins of that kind."""
