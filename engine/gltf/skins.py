"""Skins: joints and inverse bind matrices; joint matrices for the renderer's GPU skinning and
for CPU-skinned bounds.

Per the spec, a skinned mesh's own node transform is ignored: the joint matrices
``world[joint] · inverse_bind`` already carry the vertices into the scene.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .accessors import FLOAT, read_accessor
from .document import Document, get_list, get_str


@dataclass
class Skin:
    name: str
    joints: list[int]
    inverse_bind_matrices: np.ndarray   # (J, 4, 4) f64
    skeleton: int | None


def read_skins(doc: Document, n_nodes: int) -> list[Skin]:
    skins = []
    for i, entry in enumerate(doc.items("skins")):
        where = f"skins[{i}]"
        joints = get_list(doc, entry, "joints", where)
        if not joints:
            doc.fail(f"{where}.joints: empty")
        for j in joints:
            if not isinstance(j, int) or isinstance(j, bool) or not 0 <= j < n_nodes:
                doc.fail(f"{where}.joints: {j!r} is not a node index")
        if "inverseBindMatrices" in entry:
            acc = doc.index(entry, "inverseBindMatrices", "accessors", where)
            m = read_accessor(doc, acc, f"{where}.inverseBindMatrices", (("MAT4",), (FLOAT,)))
            if len(m) < len(joints):
                doc.fail(f"{where}.inverseBindMatrices: {len(m)} matrices for {len(joints)} joints")
            ibm = m[:len(joints)].astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
            if not np.all(np.isfinite(ibm)):
                doc.fail(f"{where}.inverseBindMatrices: not finite")
        else:
            ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4)).copy()
        skins.append(Skin(get_str(doc, entry, "name", where, ""), list(joints), ibm,
                          doc.index(entry, "skeleton", "nodes", where)))
    return skins


def joint_matrices(skin: Skin, world: np.ndarray) -> np.ndarray:
    """(J, 4, 4) ``world[joint] @ inverse_bind`` for world matrices (n, 4, 4)."""
    return world[np.asarray(skin.joints)] @ skin.inverse_bind_matrices


def skin_positions(positions: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                   matrices: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """(N, 3) linear-blend skinned positions, float64, in chunks to bound memory."""
    out = np.empty((len(positions), 3))
    for s in range(0, len(positions), chunk):
        p = positions[s:s + chunk].astype(np.float64)
        m = np.einsum("nk,nkij->nij", weights[s:s + chunk].astype(np.float64),
                      matrices[joints[s:s + chunk].astype(np.int64)])
        out[s:s + chunk] = np.einsum("nij,nj->ni", m[:, :3, :3], p) + m[:, :3, 3]
    return out
