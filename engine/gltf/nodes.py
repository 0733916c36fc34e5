"""The node hierarchy: nodes, their parents, the default scene's roots, and world matrices.

The graph must be a forest (the spec's rule): a node with two parents or a cycle is refused at
load, so world matrices are computed level by level from the roots without recursion.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .document import Document, get_list, get_numbers, get_str
from ..geometry import decompose_matrix, safe_quaternions


@dataclass
class Node:
    name: str = ""
    children: list[int] = field(default_factory=list)
    mesh: int | None = None
    skin: int | None = None
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))  # xyzw
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    matrix: np.ndarray | None = None   # (4, 4) when the file gives one; TRS then holds its
                                       # decomposition (used only if an animation targets it)


@dataclass
class Hierarchy:
    """Parents and the order world matrices are computed in (each level after its parents)."""

    parents: np.ndarray                # (n,) int, −1 for a root
    levels: list[np.ndarray]           # node indices by depth


def read_nodes(doc: Document) -> list[Node]:
    nodes = []
    n_nodes = len(doc.items("nodes"))
    for i, entry in enumerate(doc.items("nodes")):
        where = f"nodes[{i}]"
        children = get_list(doc, entry, "children", where)
        for c in children:
            if not isinstance(c, int) or isinstance(c, bool) or not 0 <= c < n_nodes:
                doc.fail(f"{where}.children: {c!r} is not a node index")
        node = Node(name=get_str(doc, entry, "name", where, ""), children=list(children),
                    mesh=doc.index(entry, "mesh", "meshes", where),
                    skin=doc.index(entry, "skin", "skins", where))
        matrix = get_numbers(doc, entry, "matrix", where, 16, None)
        if matrix is not None:
            node.matrix = np.array(matrix).reshape(4, 4).T          # column-major in the file
            node.translation, node.rotation, node.scale = decompose_matrix(node.matrix)
        else:
            node.translation = np.array(get_numbers(doc, entry, "translation", where, 3, [0.0] * 3))
            rotation = get_numbers(doc, entry, "rotation", where, 4, [0.0, 0.0, 0.0, 1.0])
            if np.linalg.norm(rotation) < 1e-6:
                doc.fail(f"{where}.rotation: a zero quaternion is not a rotation")
            node.rotation = safe_quaternions(rotation)
            node.scale = np.array(get_numbers(doc, entry, "scale", where, 3, [1.0] * 3))
        nodes.append(node)
    return nodes


def build_hierarchy(doc: Document, nodes: list[Node]) -> Hierarchy:
    parents = np.full(len(nodes), -1, dtype=np.int64)
    for i, node in enumerate(nodes):
        for c in node.children:
            if c == i:
                doc.fail(f"nodes[{i}] is its own child (a cycle in the node graph)")
            if parents[c] >= 0:
                doc.fail(f"nodes[{c}] has two parents (nodes {parents[c]} and {i})")
            parents[c] = i
    levels = []
    level = np.flatnonzero(parents < 0)
    seen = len(level)
    while level.size:
        levels.append(level)
        level = np.array([c for p in level for c in nodes[p].children], dtype=np.int64)
        seen += len(level)
    if seen < len(nodes):
        doc.fail("the node graph has a cycle (nodes unreachable from any root)")
    return Hierarchy(parents, levels)


def scene_roots(doc: Document, hierarchy: Hierarchy) -> list[int]:
    """The default scene's root nodes (``scene``, else the first scene, else every root)."""
    scenes = doc.items("scenes")
    if not scenes:
        return [int(i) for i in np.flatnonzero(hierarchy.parents < 0)]
    index = doc.index(doc.json, "scene", "scenes", "gltf")
    where = f"scenes[{index or 0}]"
    roots = get_list(doc, scenes[index or 0], "nodes", where)
    for r in roots:
        if not isinstance(r, int) or isinstance(r, bool) or not 0 <= r < len(hierarchy.parents):
            doc.fail(f"{where}.nodes: {r!r} is not a node index")
        if hierarchy.parents[r] >= 0:
            doc.fail(f"{where}.nodes: node {r} is not a root (its parent is node "
                     f"{hierarchy.parents[r]})")
    if len(set(roots)) != len(roots):
        doc.fail(f"{where}.nodes: a node is listed twice")
    return list(roots)


def world_from_local(hierarchy: Hierarchy, local: np.ndarray) -> np.ndarray:
    """(n, 4, 4) world matrices from local ones, one batched product per depth."""
    world = local.copy()
    for level in hierarchy.levels[1:]:
        world[level] = world[hierarchy.parents[level]] @ local[level]
    return world
