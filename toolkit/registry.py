"""Building the plugin manager and looking plugins up by kind and name.

Nothing happens at import: :func:`make_plugin_manager` and :func:`make_registry` build a
fresh manager each call (no global state). Built-in plugin modules are registered through the
same hooks as third-party ones; third parties are found through the entry-point group
``hiercorr``.
"""

from __future__ import annotations

import importlib
import inspect
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from types import ModuleType
from typing import Any

import pluggy

from . import hookspecs
from .errors import ConfigError, DuplicatePluginError, PluginError, UnknownPluginError

__all__ = [
    "BUILTIN_MODULES",
    "DISABLE_ENV",
    "PluginInfo",
    "ParamInfo",
    "Registry",
    "make_plugin_manager",
    "make_registry",
]

log = logging.getLogger(__name__)

BUILTIN_MODULES: tuple[str, ...] = (
    "hiercorr.plugins.harris3d",
    "hiercorr.plugins.iss",
    "hiercorr.plugins.spectral_descriptors",
    "hiercorr.plugins.geodesics",
    "hiercorr.plugins.clustering",
    "hiercorr.plugins.solver_pulp",
    "hiercorr.plugins.solver_simple",
    "hiercorr.plugins.solver_game",
    "hiercorr.plugins.matchers",
    "hiercorr.plugins.executors",
    "hiercorr.plugins.refiners",
    "hiercorr.plugins.partial_refiner",
)
"""Modules of :mod:`hiercorr.plugins` registered by every manager (unless blocked)."""

DISABLE_ENV = "HIERCORR_DISABLE_PLUGINS"
"""Environment variable: comma-separated plugin names (``iss``, ``keypoint_detector:iss``) or
plugin sources (built-in module paths, entry-point names) to leave out."""


@dataclass(frozen=True)
class ParamInfo:
    """One constructor parameter of a plugin class."""

    name: str
    default: Any
    annotation: str
    doc: str


@dataclass(frozen=True)
class PluginInfo:
    """A registered plugin class and where it came from."""

    kind: str
    name: str
    cls: type
    source: str
    distribution: str
    version: str

    @property
    def summary(self) -> str:
        """First line of the class docstring."""
        doc = inspect.getdoc(self.cls) or ""
        return doc.strip().splitlines()[0] if doc.strip() else ""

    def parameters(self) -> list[ParamInfo]:
        """The keyword parameters of the plugin class with defaults and numpydoc text."""
        docs = _numpydoc_params(inspect.getdoc(self.cls) or "")
        out = []
        for p in inspect.signature(self.cls).parameters.values():
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            default = None if p.default is inspect.Parameter.empty else p.default
            ann = p.annotation if isinstance(p.annotation, str) else getattr(p.annotation, "__name__", str(p.annotation))
            if p.annotation is inspect.Parameter.empty:
                ann = ""
            out.append(ParamInfo(p.name, default, ann, docs.get(p.name, "")))
        return out

    def defaults(self) -> dict[str, Any]:
        """Parameter name -> default value."""
        return {p.name: p.default for p in self.parameters()}

    def create(self, params: Mapping[str, Any]) -> Any:
        """Instantiate the plugin with ``params``, checking every name.

        Raises
        ------
        ConfigError
            If a parameter is unknown (the message lists the valid ones) or invalid.
        """
        valid = [p.name for p in self.parameters()]
        unknown = sorted(set(params) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown parameter(s) {unknown} for {self.kind} {self.name!r}; "
                f"valid parameters: {valid or 'none'}"
            )
        try:
            return self.cls(**dict(params))
        except ConfigError:
            raise
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"bad parameters for {self.kind} {self.name!r}: {exc}") from exc


def _numpydoc_params(doc: str) -> dict[str, str]:
    """Parse the 'Parameters' section of a numpydoc docstring into name -> text."""
    lines = doc.splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == "Parameters")
    except StopIteration:
        return out
    body = lines[start + 2:]
    # the section ends where the next one's title stands above its underline of dashes
    end = next((i - 1 for i, ln in enumerate(body) if ln.strip() and set(ln.strip()) == {"-"}), len(body))
    current = None
    for ln in body[:end]:
        if ln and not ln.startswith(" "):
            current = ln.split(":")[0].strip()
            out[current] = ""
        elif current and ln.strip():
            out[current] = (out[current] + " " + ln.strip()).strip()
    return out


def _is_entry_point(name: str) -> bool:
    return any(ep.name == name for ep in metadata.entry_points(group=hookspecs.PROJECT))


def _disabled_from_env() -> set[str]:
    raw = os.environ.get(DISABLE_ENV, "")
    return {part.strip() for part in raw.split(",") if part.strip()}


def make_plugin_manager(entry_points: bool = True, blocked: Iterable[str] = (),
                        extra: Iterable[object] = ()) -> pluggy.PluginManager:
    """Build a plugin manager with the built-ins, third-party entry points and ``extra``.

    Parameters
    ----------
    entry_points : bool
        Load third-party plugins from the entry-point group ``hiercorr``.
    blocked : iterable of str
        Plugin names (built-in module paths such as ``"hiercorr.plugins.iss"`` or
        entry-point names) to leave out; joined with those in ``$HIERCORR_DISABLE_PLUGINS``.
    extra : iterable of object
        Further plugin objects (modules or instances with hook implementations), registered
        after the others; used by tests and by programs that define plugins inline.

    Returns
    -------
    pluggy.PluginManager
        The manager; ``manager.hiercorr_load_failures`` lists ``(name, message)`` of
        third-party plugins that failed to import and were skipped.

    Raises
    ------
    PluginError
        If a hook implementation has no matching hookspec (a misspelt hook name).
    """
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    # only module and entry-point names block here; plugin names are left out by Registry.without
    skip = {n for n in set(blocked) | _disabled_from_env() if "." in n or _is_entry_point(n)}
    for name in skip:
        pm.set_blocked(name)
    failures: list[tuple[str, str]] = []
    distributions: dict[str, tuple[str, str]] = {}
    for modname in BUILTIN_MODULES:
        if modname in skip:
            continue
        pm.register(importlib.import_module(modname), name=modname)
    if entry_points:
        for ep in metadata.entry_points(group=hookspecs.PROJECT):
            if ep.name in skip or pm.is_blocked(ep.name) or pm.get_plugin(ep.name) is not None:
                continue
            try:
                plugin = ep.load()
            except Exception as exc:  # a broken third-party plugin must not stop the others
                dist = ep.dist.name if ep.dist else "?"
                msg = f"{type(exc).__name__}: {exc}"
                log.warning("plugin %r (distribution %s) failed to load and is skipped: %s", ep.name, dist, msg)
                failures.append((ep.name, msg))
                continue
            pm.register(plugin, name=ep.name)
            if ep.dist is not None:
                distributions[ep.name] = (ep.dist.name, ep.dist.version)
    for obj in extra:
        pm.register(obj)
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        raise PluginError(
            f"a plugin implements a hook that does not exist: {exc}; valid hooks: "
            f"{sorted(hookspecs.HOOK_KINDS.values())}"
        ) from exc
    pm.hiercorr_load_failures = failures  # type: ignore[attr-defined]
    pm.hiercorr_distributions = distributions  # type: ignore[attr-defined]
    return pm


def _plugin_origin(pm: pluggy.PluginManager, plugin: object) -> tuple[str, str, str]:
    """(source name, distribution, version) of a registered plugin object."""
    source = pm.get_name(plugin) or ""
    if not isinstance(plugin, ModuleType) and (not source or source.isdigit()):
        source = f"{type(plugin).__module__}.{type(plugin).__qualname__}"  # an unnamed object
    dists: dict[str, tuple[str, str]] = getattr(pm, "hiercorr_distributions", {})
    if source in dists:
        return (source, *dists[source])
    if isinstance(plugin, ModuleType) and plugin.__name__.startswith("hiercorr."):
        from . import __version__

        return source, "hiercorr", __version__
    return source, "?", "?"


class Registry:
    """Plugin classes by kind and name, collected from a plugin manager's hooks.

    Parameters
    ----------
    pm : pluggy.PluginManager
        A manager from :func:`make_plugin_manager`.

    Raises
    ------
    DuplicatePluginError
        If two plugins register one name for one kind (the message names both sources).
    PluginError
        If a registered object is not a class with a string ``name``.
    """

    def __init__(self, pm: pluggy.PluginManager) -> None:
        self.plugin_manager = pm
        self.load_failures: list[tuple[str, str]] = list(getattr(pm, "hiercorr_load_failures", []))
        self._plugins: dict[str, dict[str, PluginInfo]] = {k: {} for k in hookspecs.KINDS}
        for kind, spec in hookspecs.KINDS.items():
            hook = getattr(pm.hook, spec.hook)
            for impl in hook.get_hookimpls():
                origin = _plugin_origin(pm, impl.plugin)
                impl.function(register=self._make_register(kind, origin))

    def _make_register(self, kind: str, origin: tuple[str, str, str]):
        def register(cls: type) -> None:
            name = getattr(cls, "name", None)
            if not isinstance(cls, type) or not isinstance(name, str) or not name:
                raise PluginError(
                    f"{origin[0]} registered {cls!r} as a {kind}: expected a class with a "
                    "non-empty string class attribute 'name'"
                )
            method = hookspecs.KINDS[kind].method
            if not callable(getattr(cls, method, None)):
                raise PluginError(
                    f"{origin[0]} registered {cls.__name__} as the {kind} {name!r}, but the class has no "
                    f"method {method!r}; a {kind} must provide {hookspecs.KINDS[kind].contract}"
                )
            existing = self._plugins[kind].get(name)
            if existing is not None:
                raise DuplicatePluginError(
                    f"two plugins register the {kind} {name!r}: {existing.source} "
                    f"({existing.distribution}) and {origin[0]} ({origin[1]})"
                )
            self._plugins[kind][name] = PluginInfo(kind, name, cls, *origin)

        return register

    @property
    def kinds(self) -> tuple[str, ...]:
        """The plugin kinds."""
        return tuple(self._plugins)

    def available(self, kind: str) -> list[str]:
        """Sorted names of the plugins of ``kind``."""
        self._check_kind(kind)
        return sorted(self._plugins[kind])

    def get(self, kind: str, name: str) -> PluginInfo:
        """The plugin of ``kind`` called ``name``.

        Raises
        ------
        UnknownPluginError
            If there is none; the message lists the available names.
        """
        self._check_kind(kind)
        try:
            return self._plugins[kind][name]
        except KeyError:
            raise UnknownPluginError(
                f"no {kind} plugin is called {name!r}; available: {self.available(kind)}"
            ) from None

    def create(self, kind: str, name: str, params: Mapping[str, Any] | None = None) -> Any:
        """Instantiate the plugin ``name`` of ``kind`` with ``params``."""
        return self.get(kind, name).create(params or {})

    def all(self) -> list[PluginInfo]:
        """Every registered plugin, by kind then name."""
        return [self._plugins[k][n] for k in self._plugins for n in sorted(self._plugins[k])]

    def without(self, names: Iterable[str]) -> "Registry":
        """This registry less some plugins.

        Parameters
        ----------
        names : iterable of str
            Each a plugin name (``"iss"``), a kind-qualified name (``"keypoint_detector:iss"``),
            or the source a plugin came from (a module path such as ``"hiercorr.plugins.iss"``
            or an entry-point name), which leaves out everything that source registered.

        Returns
        -------
        Registry
            A new registry; this one is unchanged.

        Raises
        ------
        ConfigError
            If a name matches no registered plugin and no source (a typo would otherwise
            disable nothing, silently); the message lists what can be disabled.
        """
        names = [str(n) for n in names]
        sources = {info.source for info in self.all()} | set(BUILTIN_MODULES)
        unknown = [n for n in names if not any(self._matches(info, n) for info in self.all())
                   and n not in sources and not _is_entry_point(n)]
        if unknown:
            known = sorted({info.name for info in self.all()})
            raise ConfigError(
                f"cannot disable {unknown}: no plugin or plugin source has that name; plugin names: "
                f"{known}; sources: {sorted(sources)}"
            )
        out = Registry.__new__(Registry)
        out.plugin_manager = self.plugin_manager
        out.load_failures = list(self.load_failures)
        out._plugins = {kind: {name: info for name, info in plugins.items()
                               if not any(self._matches(info, n) for n in names)}
                        for kind, plugins in self._plugins.items()}
        return out

    @staticmethod
    def _matches(info: PluginInfo, name: str) -> bool:
        return name in (info.name, f"{info.kind}:{info.name}", info.source)

    def _check_kind(self, kind: str) -> None:
        if kind not in self._plugins:
            raise ConfigError(f"unknown plugin kind {kind!r}; kinds: {list(self._plugins)}")


def make_registry(entry_points: bool = True, blocked: Iterable[str] = (),
                  extra: Iterable[object] = ()) -> Registry:
    """The registry of every plugin, less those in ``blocked`` and ``$HIERCORR_DISABLE_PLUGINS``.

    Parameters
    ----------
    entry_points, extra
        As for :func:`make_plugin_manager`.
    blocked : iterable of str
        Plugin names (``"iss"``, ``"keypoint_detector:iss"``) or plugin sources (module paths,
        entry-point names) to leave out; see :meth:`Registry.without`. Sources are not even
        imported.

    Raises
    ------
    ConfigError
        If a name in ``blocked`` (or the environment variable) matches nothing.
    """
    names = list(blocked) + sorted(_disabled_from_env())
    registry = Registry(make_plugin_manager(entry_points=entry_points, blocked=names, extra=extra))
    by_name = [n for n in names if n not in set(BUILTIN_MODULES) and not _is_entry_point(n)]
    return registry.without(by_name) if by_name else registry
