"""The plugin contract of hiercorr: one register-callback hook per plugin kind.

A plugin module (built-in or third-party) implements any of these hooks with
:data:`hiercorr.hookimpl` and calls ``register`` once per plugin class it provides::

    from hiercorr import hookimpl

    @hookimpl
    def hiercorr_register_keypoint_detectors(register):
        register(FarthestPointDetector)

Every plugin class carries its registry name as the class attribute ``name`` and takes its
parameters as keyword-only constructor arguments with defaults (a frozen, keyword-only
dataclass is the easy way). What each kind's instances must do is written down once, as a
:class:`typing.Protocol` in :mod:`hiercorr.protocols`; :data:`KINDS` ties each kind to its hook
and protocol, and everything else (the registry's checks, the config's stages, the plugin
reference, the conformance checks, these hooks' docstrings) is derived from it. Third-party
packages expose their hook module through the entry-point group ``hiercorr``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass

import pluggy

from . import protocols

__all__ = ["hookspec", "hookimpl", "PROJECT", "KINDS", "HOOK_KINDS", "PluginKind", "Register"]

PROJECT = "hiercorr"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

Register = Callable[[type], None]
"""The callback each hook receives: ``register(PluginClass)``."""


@hookspec
def hiercorr_register_keypoint_detectors(register: Register) -> None:
    ...


@hookspec
def hiercorr_register_descriptors(register: Register) -> None:
    ...


@hookspec
def hiercorr_register_geodesic_solvers(register: Register) -> None:
    ...


@hookspec
def hiercorr_register_clusterers(register: Register) -> None:
    ...


@hookspec
def hiercorr_register_iqp_solvers(register: Register) -> None:
    ...


@hookspec
def hiercorr_register_matchers(register: Register) -> None:
    ...


@hookspec
def hiercorr_register_executors(register: Register) -> None:
    ...


@hookspec
def hiercorr_register_refiners(register: Register) -> None:
    ...


@dataclass(frozen=True)
class PluginKind:
    """One plugin kind: the hook that registers it and the protocol its instances follow.

    Attributes
    ----------
    name : str
        The kind's name (``"keypoint_detector"``), used in configs, errors and the registry.
    hook : str
        The register hook (``"hiercorr_register_keypoint_detectors"``).
    protocol : type
        The :class:`typing.Protocol` of :mod:`hiercorr.protocols` that instances follow.
    method : str
        The one method a plugin class must have; checked at registration.
    """

    name: str
    hook: str
    protocol: type
    method: str

    @property
    def contract(self) -> str:
        """The method's signature and first docstring line, read from the protocol."""
        fn = getattr(self.protocol, self.method)
        sig = str(inspect.signature(fn)).replace("(self, ", "(").replace("'", "").replace('"', "")
        doc = (inspect.getdoc(fn) or "").strip().splitlines()
        return f"{self.method}{sig}" + (f": {doc[0]}" if doc else "")


KINDS: dict[str, PluginKind] = {k.name: k for k in (
    PluginKind("keypoint_detector", "hiercorr_register_keypoint_detectors", protocols.KeypointDetector, "detect"),
    PluginKind("descriptor", "hiercorr_register_descriptors", protocols.Descriptor, "compute"),
    PluginKind("geodesic_solver", "hiercorr_register_geodesic_solvers", protocols.GeodesicSolver, "distances"),
    PluginKind("clusterer", "hiercorr_register_clusterers", protocols.Clusterer, "cluster"),
    PluginKind("iqp_solver", "hiercorr_register_iqp_solvers", protocols.IQPSolver, "solve"),
    PluginKind("matcher", "hiercorr_register_matchers", protocols.Matcher, "match"),
    PluginKind("executor", "hiercorr_register_executors", protocols.Executor, "map_unordered"),
    PluginKind("refiner", "hiercorr_register_refiners", protocols.Refiner, "refine"),
)}
"""Every plugin kind: the single source of the plugin contract. The hookspecs above, the
registry, the config's stages, the plugin reference and the conformance checks all read it."""

HOOK_KINDS: dict[str, str] = {k.name: k.hook for k in KINDS.values()}
"""Plugin kind -> the hook that registers plugins of that kind (derived from :data:`KINDS`)."""


def _document_hooks() -> None:
    """Each hookspec's docstring states its kind's contract, read from the protocol."""
    for kind in KINDS.values():
        spec = globals()[kind.hook]
        spec.__doc__ = (f"Register {kind.name} plugins: classes whose instances follow "
                        f":class:`hiercorr.protocols.{kind.protocol.__name__}`, "
                        f"``{kind.contract}``.")


_document_hooks()
