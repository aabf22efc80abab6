"""hiercorr: hierarchical point correspondences between non-rigid 3D shapes.

The public API; importing it loads no plugin and has no side effects.
"""

from __future__ import annotations

__version__ = "0.1.0"

from hiercorr.bench.demo import DemoPair, demo_pair

from .errors import (
    ConfigError,
    ConformanceError,
    DescriptorInputError,
    DuplicatePluginError,
    EvaluationError,
    FunctionalMapError,
    HiercorrError,
    HiercorrWarning,
    InvalidInputError,
    InvalidMeshError,
    InvalidSourcesError,
    ManifestError,
    MeshIOError,
    OrientationError,
    OutputExistsError,
    PeerUnavailableError,
    PluginError,
    PreparedShapeError,
    RefinementError,
    SolverError,
    SpectralDistanceError,
    SpectralError,
    TooFewKeypointsError,
    UnknownPluginError,
    UsageError,
)
from .hookspecs import hookimpl
from .iqp import IQPProblem, IQPSolution
from .mapfiles import read_vertex_map
from .mesh import Mesh
from .meshfiles import read_mesh, write_mesh
from .pipeline import Pipeline
from .prepared import PreparedShape
from .preprocess import VertexMap, clean_mesh, largest_component, simplify_mesh
from .registry import Registry, make_plugin_manager, make_registry
from .results import Correspondences, Descriptors, KeypointMatches, Keypoints, MatchResult, Spectrum
from .tree import DecompositionTree, TreeNode

__all__ = [
    "__version__",
    "hookimpl",
    "Mesh",
    "Pipeline",
    "read_mesh",
    "write_mesh",
    "read_vertex_map",
    "clean_mesh",
    "largest_component",
    "simplify_mesh",
    "VertexMap",
    "demo_pair",
    "DemoPair",
    "Keypoints",
    "Spectrum",
    "Descriptors",
    "Correspondences",
    "KeypointMatches",
    "MatchResult",
    "PreparedShape",
    "DecompositionTree",
    "TreeNode",
    "IQPProblem",
    "IQPSolution",
    "Registry",
    "make_plugin_manager",
    "make_registry",
    "HiercorrError",
    "InvalidMeshError",
    "MeshIOError",
    "ConfigError",
    "PluginError",
    "UnknownPluginError",
    "DuplicatePluginError",
    "TooFewKeypointsError",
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
    "OrientationError",
    "HiercorrWarning",
]
