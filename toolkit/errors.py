"""The exception hierarchy of hiercorr.

Every error that hiercorr raises on purpose is a :class:`HiercorrError`. Each subclass also
inherits the builtin exception it refines, so ``except ValueError`` keeps working for callers
that do not know hiercorr's classes.
"""

from __future__ import annotations

__all__ = [
    "HiercorrError",
    "InvalidMeshError",
    "MeshIOError",
    "ConfigError",
    "PluginError",
    "UnknownPluginError",
    "DuplicatePluginError",
    "TooFewKeypointsError",
    "OrientationError",
    "PartialMatchingError",
    "SolverError",
    "PreparedShapeError",
    "OutputExistsError",
    "InvalidInputError",
    "InvalidSourcesError",
    "DescriptorInputError",
    "SpectralError",
    "EvaluationError",
    "ManifestError",
    "ConformanceError",
    "UsageError",
    "RefinementError",
    "FunctionalMapError",
    "SpectralDistanceError",
    "PeerUnavailableError",
    "HiercorrWarning",
]


class HiercorrError(Exception):
    """Base class of every error hiercorr raises on purpose."""


class InvalidMeshError(HiercorrError, ValueError):
    """A mesh's arrays are not a valid triangle mesh (shape, dtype, NaN, indices, emptiness)."""


class MeshIOError(HiercorrError, OSError):
    """A mesh file is missing, unreadable, truncated or of an unsupported format."""


class ConfigError(HiercorrError, ValueError):
    """A pipeline configuration names an unknown stage, plugin or parameter, or a bad value."""


class PluginError(HiercorrError, RuntimeError):
    """A plugin could not be loaded, registered or run."""


class UnknownPluginError(ConfigError, KeyError):
    """A plugin name that no loaded plugin registers."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class DuplicatePluginError(PluginError):
    """Two plugins register the same name for the same kind."""


class TooFewKeypointsError(HiercorrError, ValueError):
    """Too few keypoints survive detection or the density filter to build a tree or match."""


class SolverError(HiercorrError, RuntimeError):
    """An IQP solver failed, found the problem infeasible, or stopped without any solution."""


class PreparedShapeError(HiercorrError, ValueError):
    """A saved prepared shape is corrupt, or was made by another version or configuration."""


class OutputExistsError(HiercorrError, FileExistsError):
    """An output file exists already and overwriting it was not asked for."""


class InvalidInputError(HiercorrError, ValueError):
    """An argument of the wrong shape, type or value: index arrays, distance matrices, sizes,
    keypoints, descriptors, options of a picture."""


class InvalidSourcesError(InvalidInputError):
    """Source vertex indices that are not a 1-d integer array within the mesh."""


class DescriptorInputError(InvalidInputError):
    """A descriptor got points or a spectrum it cannot work with."""


class SpectralError(HiercorrError, RuntimeError):
    """The Laplace-Beltrami eigenproblem could not be solved (no convergence, singular matrix,
    a mesh too small or degenerate for the number of eigenpairs asked)."""


class EvaluationError(HiercorrError, ValueError):
    """Correspondences or ground-truth maps that do not fit the meshes they are evaluated on."""


class ManifestError(HiercorrError, ValueError):
    """A benchmark manifest that is missing, not JSON, or lacks or misuses a key or file."""


class ConformanceError(HiercorrError, AssertionError):
    """A plugin does not meet the contract a conformance check tests."""


class UsageError(HiercorrError, ValueError):
    """Bad command-line usage found after parsing (exit status 2)."""


class RefinementError(HiercorrError, ValueError):
    """A refiner cannot build a dense map from what it was given (no seed pairs, spectra too
    small, a map of the wrong length)."""


class FunctionalMapError(HiercorrError, ValueError):
    """Inputs of a functional-map computation that do not fit together (shapes, sizes, seeds)."""


class SpectralDistanceError(HiercorrError, ValueError):
    """Bad input to a spectral distance (shapes, kind, time, too few eigenpairs)."""


class PeerUnavailableError(HiercorrError, ImportError):
    """A comparator's package is not installed."""


class HiercorrWarning(UserWarning):
    """A recoverable problem; also recorded in :attr:`MatchResult.warnings`."""


class OrientationError(HiercorrError, ValueError):
    """Orientation frames (:mod:`hiercorr.orientation`) got inconsistent or non-finite input."""


class PartialMatchingError(HiercorrError, ValueError):
    """Partial matching (issue 15) was given settings or shapes it cannot work with."""
