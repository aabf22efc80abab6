"""The decomposition tree (Section 3.2): the data model, saving and printing.

Building the tree (Algorithm 1) lives in :mod:`hiercorr.decomposition`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._arrays import readonly, set_frozen
from .errors import PreparedShapeError

__all__ = ["TreeNode", "DecompositionTree"]


@dataclass(frozen=True, eq=False)
class TreeNode:
    """One node of a decomposition tree.

    Attributes
    ----------
    id : int
        Position in :attr:`DecompositionTree.nodes` (the root is 0).
    parent : int
        Parent id, -1 for the root.
    level : int
        Depth (root 0).
    keypoints : (c,) int64
        The node's keypoints, as indices into the prepared shape's keypoints.
    medoid : int
        The medoid keypoint (Eq. 6), an index into the prepared shape's keypoints.
    area : float
        Area of the node's patch divided by the area of the whole shape (root: 1).
    descriptor : (d,) float64
        Region descriptor: mean region descriptor (HKS) of its keypoints (Eq. 7).
    center : (3,) float64
        Centre of the smallest sphere enclosing the keypoints.
    radius : float
        Radius of that sphere (in the working mesh's normalised units).
    children : tuple of int
        Child ids (empty for a leaf).
    child_distances : (c, c) float64
        d_reg between children (Eq. 8): geodesic distance between their medoids, normalised by
        sqrt(area of the shape). Shape (0, 0) for a leaf.
    patch_faces : (f,) int64
        Faces of the working mesh that make up the node's patch (for pictures).
    """

    id: int
    parent: int
    level: int
    keypoints: NDArray[np.int64]
    medoid: int
    area: float
    descriptor: NDArray[np.float64]
    center: NDArray[np.float64]
    radius: float
    children: tuple[int, ...]
    child_distances: NDArray[np.float64]
    patch_faces: NDArray[np.int64]

    def __post_init__(self) -> None:
        set_frozen(self, "keypoints", readonly(self.keypoints, np.int64))
        set_frozen(self, "descriptor", readonly(self.descriptor, np.float64))
        set_frozen(self, "center", readonly(self.center, np.float64))
        cd = np.asarray(self.child_distances, dtype=np.float64).reshape(len(self.children), len(self.children))
        set_frozen(self, "child_distances", readonly(cd))
        set_frozen(self, "patch_faces", readonly(self.patch_faces, np.int64))
        set_frozen(self, "children", tuple(int(c) for c in self.children))

    @property
    def is_leaf(self) -> bool:
        """True when the node has no children."""
        return not self.children

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (lists for arrays)."""
        return {
            "id": self.id, "parent": self.parent, "level": self.level,
            "keypoints": self.keypoints.tolist(), "medoid": self.medoid, "area": self.area,
            "descriptor": self.descriptor.tolist(), "center": self.center.tolist(),
            "radius": self.radius, "children": list(self.children),
            "child_distances": self.child_distances.tolist(),
            "patch_faces": self.patch_faces.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TreeNode":
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                id=int(d["id"]), parent=int(d["parent"]), level=int(d["level"]),
                keypoints=np.asarray(d["keypoints"], dtype=np.int64), medoid=int(d["medoid"]),
                area=float(d["area"]), descriptor=np.asarray(d["descriptor"], dtype=np.float64),
                center=np.asarray(d["center"], dtype=np.float64), radius=float(d["radius"]),
                children=tuple(d["children"]),
                child_distances=np.asarray(d["child_distances"], dtype=np.float64),
                patch_faces=np.asarray(d["patch_faces"], dtype=np.int64),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PreparedShapeError(f"a saved tree node is malformed: {exc}") from None


@dataclass(frozen=True, eq=False)
class DecompositionTree:
    """A decomposition tree: nodes in breadth-first order, the root first.

    Attributes
    ----------
    nodes : tuple of TreeNode
    """

    nodes: tuple[TreeNode, ...]

    def __post_init__(self) -> None:
        nodes = tuple(self.nodes)
        if not nodes:
            raise PreparedShapeError("a decomposition tree needs at least a root node")
        for i, node in enumerate(nodes):
            if node.id != i or any(not (0 < c < len(nodes)) for c in node.children):
                raise PreparedShapeError(f"tree node {i} has a bad id or child ids")
        set_frozen(self, "nodes", nodes)

    @property
    def root(self) -> TreeNode:
        """The root node."""
        return self.nodes[0]

    def __len__(self) -> int:
        return len(self.nodes)

    def __getitem__(self, i: int) -> TreeNode:
        return self.nodes[i]

    def __iter__(self) -> Iterator[TreeNode]:
        return iter(self.nodes)

    def children(self, node: TreeNode | int) -> list[TreeNode]:
        """The child nodes of ``node``."""
        n = self.nodes[node] if isinstance(node, int) else node
        return [self.nodes[c] for c in n.children]

    @property
    def depth(self) -> int:
        """Largest level of any node."""
        return max(n.level for n in self.nodes)

    def levels(self) -> list[list[TreeNode]]:
        """Nodes grouped by level, root first."""
        out: list[list[TreeNode]] = [[] for _ in range(self.depth + 1)]
        for n in self.nodes:
            out[n.level].append(n)
        return out

    def leaves(self) -> list[TreeNode]:
        """All leaf nodes."""
        return [n for n in self.nodes if n.is_leaf]

    def summary(self) -> str:
        """A level-by-level text description (what ``hiercorr tree`` prints)."""
        lines = []
        for lvl, nodes in enumerate(self.levels()):
            lines.append(f"level {lvl}: {len(nodes)} region(s)")
            for n in nodes:
                kind = "leaf" if n.is_leaf else f"{len(n.children)} children"
                if not n.is_leaf:  # the clustering leaves keypoints between clusters out of the level
                    inside = np.unique(np.concatenate([self.nodes[c].keypoints for c in n.children]))
                    if inside.size < n.keypoints.size:
                        kind += f" ({n.keypoints.size - inside.size} keypoints in none of them)"
                lines.append(
                    f"  node {n.id:3d} (parent {n.parent:3d}): {n.keypoints.size:3d} keypoints, "
                    f"area {n.area:.3f}, medoid {n.medoid}, {kind}"
                )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict."""
        return {"nodes": [n.to_dict() for n in self.nodes]}

    def plot(self, mesh: Any, keypoint_vertices: Any, path: Any, *, force: bool = False, **kwargs: Any) -> Any:
        """Draw the regions of each level, as in the paper's Figure 1 (see
        :func:`hiercorr.viz.plotting.render_tree`).

        Parameters
        ----------
        mesh : Mesh
            The working mesh the tree was built on (``PreparedShape.mesh``).
        keypoint_vertices : (k,) int64
            ``PreparedShape.keypoints.indices``.
        path : path-like
            The PNG to write.
        """
        from hiercorr.viz.plotting import render_tree

        return render_tree(mesh, self, keypoint_vertices, path, force=force, **kwargs)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "DecompositionTree":
        """Inverse of :meth:`to_dict`."""
        try:
            nodes = d["nodes"]
        except (KeyError, TypeError):
            raise PreparedShapeError("a saved tree has no 'nodes'") from None
        return cls(tuple(TreeNode.from_dict(n) for n in nodes))
