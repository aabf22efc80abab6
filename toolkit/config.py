"""The pipeline configuration: which plugin runs each stage, with which parameters.

A configuration is a dict (or a TOML file of the same shape). Plugin stages name their plugin
with ``use`` and give its parameters beside it; core sections hold plain settings::

    [keypoints]
    use = "harris3d"
    n_points = 100

    [preprocess]
    target_vertices = 10000

Anything left out takes its default. Unknown sections, plugins and parameters are errors that
list the valid choices. :func:`resolve_config` returns the full configuration, every parameter
spelt out, which travels with every result.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .params import check_bool, check_bool_or_auto, check_float, check_int
from .partial import PARTIAL_DEFAULTS
from .preprocess import AREA_SMOOTHING
from .registry import Registry

__all__ = [
    "PLUGIN_STAGES",
    "DEFAULT_PLUGINS",
    "CORE_DEFAULTS",
    "PREPARE_SECTIONS",
    "load_config",
    "resolve_config",
    "config_digest",
]

PLUGIN_STAGES: dict[str, str] = {
    "keypoints": "keypoint_detector",
    "geodesics": "geodesic_solver",
    "region_descriptor": "descriptor",
    "point_descriptor": "descriptor",
    "clustering": "clusterer",
    "matching": "matcher",
    "solver": "iqp_solver",
    "refine": "refiner",
}
"""Stage name -> plugin kind."""

DEFAULT_PLUGINS: dict[str, str] = {
    "keypoints": "harris3d",
    "geodesics": "heat",
    "region_descriptor": "hks",
    "point_descriptor": "wks",
    "clustering": "adaptive_medoid",
    "matching": "hierarchical",
    "solver": "pulp",
    "refine": "fmap",
}
"""The paper's choices (docs/paper-reading.md): Harris 3D, HKS for regions, WKS for points, adaptive medoid
clustering, hierarchical matching; the IQP through PuLP. Geodesics by the heat method rather
than the paper's fast marching: as accurate (0.73% against 0.77% mean error on a 10k-vertex
sphere) and 3.6x faster (100 sources on 10k vertices, same run), so preparation stays within
its budget; ``geodesics = "fast_marching"`` restores the paper's choice. ``refine``: the dense map (issue 12;
``refine = "none"`` is the paper's sparse output only)."""

CORE_DEFAULTS: dict[str, dict[str, Any]] = {
    "preprocess": {"target_vertices": 10000, "clean": True, "largest_component": True, "spike_ratio": 3.0,
                   "area_smoothing": AREA_SMOOTHING},
    "spectrum": {"n_eigenpairs": 100, "refine_eigenpairs": 160},
    "density": {"enabled": True, "cutoff": "auto"},
    "tree": {"leaf_area": 0.1, "max_depth": 8},
    "plugins": {"disable": []},
    "partial": dict(PARTIAL_DEFAULTS),  # issue 15: see hiercorr.partial
    "parallel": {"processes": 2},
}
"""Core settings. ``target_vertices``: simplify to about this many vertices (Section 5.1:
10,000). ``spike_ratio``: move every vertex whose offset from its neighbours' mean exceeds this
many ring radii (an outlier of a scan, SHREC'10's shot noise) to that mean, after cleaning and
before simplification (:mod:`hiercorr.spikes`; 0: off, the paper's behaviour). ``n_eigenpairs``:
Laplace-Beltrami eigenpairs for HKS/WKS (and spectral distances).
``refine_eigenpairs``: eigenpairs kept for the dense refinement (its last ZoomOut steps reach
them; the ones above ``n_eigenpairs`` come from a second, sliced solve,
:func:`hiercorr.spectral.extend_spectrum`; docs/paper-reading.md, "Issue 12, fifth session"). ``density.cutoff``: the
density filter's cut-off (Eq. 1), a number or ``"auto"`` (the rule of
:func:`hiercorr.density.density_cutoff`). ``leaf_area``: a node whose patch is smaller than
this fraction of the shape is a leaf (Algorithm 1, line 3). ``plugins.disable``: plugin names
(``"iss"``), kind-qualified names, or plugin module or entry-point names to leave out.
``partial``: keep only mutually consistent matches after the matcher and leave the other
keypoints unmatched (:data:`hiercorr.partial.PARTIAL_DEFAULTS`). ``parallel.processes``: the
processes one preparation may use; 2 computes the keypoints' geodesics in a forked second
process while this one solves the eigenpairs (:mod:`hiercorr.beside`: Linux with 2+ usable cores;
the same prepared shape to the bit, so it is not part of the cache key), 1 one after the other."""

PREPARE_SECTIONS: tuple[str, ...] = (
    "preprocess", "spectrum", "density", "tree",
    "keypoints", "geodesics", "region_descriptor", "point_descriptor", "clustering",
)
"""The sections that shape preparation depends on (the prepared-shape cache key)."""


def load_config(source: Mapping[str, Any] | str | os.PathLike[str] | None) -> dict[str, Any]:
    """Read a configuration from a dict (copied) or a TOML file.

    Raises
    ------
    ConfigError
        If the file is missing, not TOML, or the value is neither a mapping nor a path.
    """
    if source is None:
        return {}
    if isinstance(source, Mapping):
        return copy.deepcopy(dict(source))
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        try:
            with path.open("rb") as fh:
                return tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"config file {path} does not exist") from None
        except IsADirectoryError:
            raise ConfigError(f"config file {path} is a folder, expected a TOML file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"config file {path} is not UTF-8 text") from None
    raise ConfigError(f"a config must be a dict or a path to a TOML file, got {type(source).__name__}")


def _check_core(section: str, values: Mapping[str, Any]) -> dict[str, Any]:
    defaults = CORE_DEFAULTS[section]
    unknown = sorted(set(values) - set(defaults))
    if unknown:
        raise ConfigError(
            f"unknown setting(s) {unknown} in [{section}]; valid settings: {sorted(defaults)}"
        )
    out = {**copy.deepcopy(defaults), **values}
    owner = f"[{section}]"
    if section == "preprocess":
        check_int(owner, "target_vertices", out["target_vertices"], low=100)
        check_bool(owner, "clean", out["clean"])
        check_bool(owner, "largest_component", out["largest_component"])
        check_float(owner, "spike_ratio", out["spike_ratio"], low=0.0)
        check_int(owner, "area_smoothing", out["area_smoothing"], low=0)
    elif section == "spectrum":
        check_int(owner, "n_eigenpairs", out["n_eigenpairs"], low=2)
        check_int(owner, "refine_eigenpairs", out["refine_eigenpairs"], low=0)
    elif section == "density":
        check_bool(owner, "enabled", out["enabled"])
        if out["cutoff"] != "auto":
            check_float(owner, "cutoff", out["cutoff"], low=0.0)
    elif section == "parallel":
        check_int(owner, "processes", out["processes"], low=1)
    elif section == "tree":
        check_float(owner, "leaf_area", out["leaf_area"], low=0.0, high=1.0, closed="neither")
        check_int(owner, "max_depth", out["max_depth"], low=1)
    elif section == "partial":
        check_bool_or_auto(owner, "enabled", out["enabled"])
        check_float(owner, "auto_area_ratio", out["auto_area_ratio"], low=0.0, high=1.0, closed="right")
        check_float(owner, "auto_cut_ratio", out["auto_cut_ratio"], low=0.0, high=1.0, closed="right")
        check_float(owner, "auto_rim_share", out["auto_rim_share"], low=0.0, high=1.0)
        check_float(owner, "auto_boundary", out["auto_boundary"], low=0.0)
        check_bool(owner, "grow", out["grow"])
        check_float(owner, "sharpness", out["sharpness"], low=0.0, closed="neither")
        check_float(owner, "tolerance", out["tolerance"], low=0.0)
        check_int(owner, "descriptor_candidates", out["descriptor_candidates"], low=0)
        check_int(owner, "grow_candidates", out["grow_candidates"], low=0)
        check_int(owner, "n_cores", out["n_cores"], low=1)
        check_bool(owner, "orientation", out["orientation"])
        check_float(owner, "border_radius", out["border_radius"], low=0.0)
        check_float(owner, "min_trust", out["min_trust"], low=0.0, high=1.0)
        check_bool(owner, "rescale_descriptors", out["rescale_descriptors"])
        check_bool(owner, "weld_cut", out["weld_cut"])
        check_bool(owner, "swap", out["swap"])
        check_bool(owner, "swap_glued", out["swap_glued"])
        check_bool(owner, "glued_whole_filter", out["glued_whole_filter"])
        from .partial_scale import AREA_RATIO_SOURCES

        if out["area_ratio"] not in AREA_RATIO_SOURCES:
            raise ConfigError(f"{owner}: area_ratio must be one of {AREA_RATIO_SOURCES}, got {out['area_ratio']!r}")
        for key, kind in (("refiner", "refiner"), ("glued_refiner", "refiner"), ("part_matcher", "matcher")):
            if not isinstance(out[key], str):
                raise ConfigError(f"{owner}: {key} must be a {kind} plugin name or \"\", got {out[key]!r}")
        check_float(owner, "glued_whole_ratio", out["glued_whole_ratio"], low=0.0, high=1.0, closed="right")
        check_float(owner, "glued_snap_radius", out["glued_snap_radius"], low=0.0)
        check_float(owner, "local_band", out["local_band"], low=0.0, high=1.0)
        check_float(owner, "local_band_ratio", out["local_band_ratio"], low=0.0, high=1.0)
    elif section == "plugins":
        disable = out["disable"]
        if not isinstance(disable, (list, tuple)) or not all(isinstance(d, str) for d in disable):
            raise ConfigError(f"[plugins] disable must be a list of plugin names, got {disable!r}")
        out["disable"] = list(disable)
    return out


def resolve_config(source: Mapping[str, Any] | str | os.PathLike[str] | None,
                   registry: Registry) -> dict[str, Any]:
    """Validate a configuration and fill in every default.

    Parameters
    ----------
    source : dict, path or None
        The user's configuration (None: all defaults).
    registry : Registry
        The plugins that can be named.

    Returns
    -------
    dict
        Every section; plugin stages as ``{"use": name, **all parameters}``.

    Raises
    ------
    ConfigError
        For an unknown section, plugin (the message lists those available), parameter (the
        message lists the valid ones) or a bad value.
    """
    user = load_config(source)
    valid = sorted([*PLUGIN_STAGES, *CORE_DEFAULTS])
    unknown = sorted(set(user) - set(valid))
    if unknown:
        raise ConfigError(f"unknown config section(s) {unknown}; valid sections: {valid}")
    out: dict[str, Any] = {}
    for section in CORE_DEFAULTS:
        values = user.get(section, {})
        if not isinstance(values, Mapping):
            raise ConfigError(f"config section [{section}] must be a table, got {values!r}")
        out[section] = _check_core(section, values)
    for stage, kind in PLUGIN_STAGES.items():
        values = user.get(stage, {})
        if isinstance(values, str):  # shorthand: keypoints = "iss"
            values = {"use": values}
        if not isinstance(values, Mapping):
            raise ConfigError(f"config section [{stage}] must be a table or a plugin name, got {values!r}")
        values = dict(values)
        name = values.pop("use", DEFAULT_PLUGINS[stage])
        if not isinstance(name, str):
            raise ConfigError(f"[{stage}] use must be a plugin name, got {name!r}")
        info = registry.get(kind, name)  # UnknownPluginError lists what is available
        info.create(values)  # validates names and values now, with the plugin's own messages
        out[stage] = {"use": name, **info.defaults(), **values}
    return out


def config_digest(config: Mapping[str, Any], sections: tuple[str, ...] = PREPARE_SECTIONS) -> str:
    """A short stable digest of the given sections of a resolved configuration."""
    payload = json.dumps({s: config.get(s) for s in sections}, sort_keys=True, default=repr)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def stage_params(config: Mapping[str, Any], stage: str) -> tuple[str, dict[str, Any]]:
    """(plugin name, parameters) of a plugin stage of a resolved configuration."""
    values = dict(config[stage])
    return values.pop("use"), values
