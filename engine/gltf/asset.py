"""The loaded model: everything the renderer and the scene commands need, as numpy arrays, and
its transforms at a time of one of its animations."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .animation import Animation, sample_channel
from .document import GltfError
from .materials import Material
from .meshes import Mesh
from .nodes import Hierarchy, Node, world_from_local
from .skins import Skin, joint_matrices, skin_positions
from ..geometry import trs_matrix


@dataclass
class DrawItem:
    """One primitive to draw. ``model_matrix`` is the node's world matrix, or the identity for a
    skinned item, whose joint matrices already place it (the spec ignores the node's own)."""

    mesh: int
    primitive: int
    node: int
    model_matrix: np.ndarray     # (4, 4) f64
    skin: int | None


@dataclass
class GltfAsset:
    path: Path
    nodes: list[Node]
    scene_roots: list[int]
    meshes: list[Mesh]
    materials: list[Material]
    images: list[np.ndarray]     # (H, W, 4) uint8 RGBA as stored
    animations: list[Animation]
    skins: list[Skin]
    hierarchy: Hierarchy
    warnings: list[str] = field(default_factory=list)

    def local_transforms(self, animation: int | None = None, time: float = 0.0) -> np.ndarray:
        """(n, 4, 4) node matrices at ``time`` seconds of ``animation`` (clamped to its span)."""
        t = np.array([n.translation for n in self.nodes], dtype=np.float64).reshape(-1, 3)
        r = np.array([n.rotation for n in self.nodes], dtype=np.float64).reshape(-1, 4)
        s = np.array([n.scale for n in self.nodes], dtype=np.float64).reshape(-1, 3)
        animated = set()
        if animation is not None:
            anim = self.animations[animation]
            time = float(np.clip(np.nan_to_num(time), 0.0, anim.duration))
            trs = {"translation": t, "rotation": r, "scale": s}
            for channel in anim.channels:
                trs[channel.path][channel.node] = sample_channel(channel, time)
                animated.add(channel.node)
        local = trs_matrix(t, r, s)
        for i, node in enumerate(self.nodes):
            if node.matrix is not None and i not in animated:
                local[i] = node.matrix
        return local

    def world_matrices(self, animation: int | None = None, time: float = 0.0) -> np.ndarray:
        """(n, 4, 4) node-to-model matrices (the model's root space is our object space)."""
        return world_from_local(self.hierarchy, self.local_transforms(animation, time))

    def joint_matrices(self, skin: int, world: np.ndarray) -> np.ndarray:
        return joint_matrices(self.skins[skin], world)

    def scene_nodes(self) -> list[int]:
        """The default scene's nodes, parents before children."""
        order, stack = [], list(reversed(self.scene_roots))
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend(reversed(self.nodes[i].children))
        return order

    def draw_list(self, world: np.ndarray) -> list[DrawItem]:
        items = []
        for i in self.scene_nodes():
            node = self.nodes[i]
            if node.mesh is None:
                continue
            for p, prim in enumerate(self.meshes[node.mesh].primitives):
                skinned = node.skin is not None and prim.joints is not None and prim.weights is not None
                items.append(DrawItem(node.mesh, p, i, np.eye(4) if skinned else world[i].copy(),
                                      node.skin if skinned else None))
        return items

    def bounds(self, animation: int | None = None, time: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned (lo, hi) of every drawn vertex (skinned where skinned), model space.
        A ``GltfError`` when the default scene draws nothing."""
        world = self.world_matrices(animation, time)
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for item in self.draw_list(world):
            prim = self.meshes[item.mesh].primitives[item.primitive]
            used = np.unique(prim.indices)
            if used.size == 0:
                continue
            if item.skin is not None:
                pts = skin_positions(prim.positions[used], prim.joints[used], prim.weights[used],
                                     self.joint_matrices(item.skin, world))
            else:
                m = item.model_matrix
                pts = prim.positions[used].astype(np.float64) @ m[:3, :3].T + m[:3, 3]
            lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
        if not np.all(np.isfinite(lo)):
            raise GltfError("the default scene draws no triangles", self.path)
        return lo, hi
