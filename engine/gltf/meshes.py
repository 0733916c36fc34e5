"""Mesh primitives as the renderer draws them: float32 attributes, triangle indices, normals and
tangents generated when the file has none.

Strips and fans become triangle lists (the spec's vertex order, so winding is kept); points and
lines are skipped with a warning. Missing normals: flat for a non-indexed primitive (its
triangles share no vertices once unwelded), area-weighted smooth for an indexed one. Missing
tangents, when the material has a normal map, as the spec asks (MikkTSpace's scheme): per
triangle from the UV derivatives, projected on each vertex's tangent plane and averaged over the
vertex's corners weighted by their angles, Gram–Schmidt against the normal, handedness in w so
that ``bitangent = cross(normal, tangent.xyz) · w`` points up the image (glTF's v runs down it).
A vertex where triangles of opposite UV handedness meet (a mirror seam: a symmetric model's two
halves sharing one texture) is split in two, each copy averaging its own side only; averaged
together, the two sides' tangents would cancel and the normal map turn wrong along the seam.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .accessors import (BYTE, FLOAT, INDEX_TYPES, SHORT, UNSIGNED_BYTE, UNSIGNED_SHORT,
                        read_accessor)
from .document import Document, get_dict, get_int, get_list, get_str
from .draco import decode_draco
from .materials import Material

TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN = 4, 5, 6

_ANY = (FLOAT, BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT)
# semantic → (allowed accessor types, allowed component types, as float)
SEMANTICS = {
    "POSITION": (("VEC3",), _ANY, True),
    "NORMAL": (("VEC3",), (FLOAT, BYTE, SHORT), True),
    "TANGENT": (("VEC4",), (FLOAT, BYTE, SHORT), True),
    "TEXCOORD_0": (("VEC2",), _ANY, True),
    "TEXCOORD_1": (("VEC2",), _ANY, True),
    "COLOR_0": (("VEC3", "VEC4"), (FLOAT, UNSIGNED_BYTE, UNSIGNED_SHORT), True),
    "JOINTS_0": (("VEC4",), (UNSIGNED_BYTE, UNSIGNED_SHORT), False),
    "WEIGHTS_0": (("VEC4",), (FLOAT, UNSIGNED_BYTE, UNSIGNED_SHORT), True),
}


@dataclass
class Primitive:
    positions: np.ndarray            # (N, 3) f32
    normals: np.ndarray              # (N, 3) f32
    tangents: np.ndarray | None      # (N, 4) f32
    uv0: np.ndarray | None           # (N, 2) f32
    uv1: np.ndarray | None
    colours: np.ndarray | None       # (N, 4) f32 linear RGBA
    joints: np.ndarray | None        # (N, 4) u16
    weights: np.ndarray | None       # (N, 4) f32
    indices: np.ndarray              # (M, 3) u32
    material: int | None


@dataclass
class Mesh:
    name: str
    primitives: list[Primitive]


def read_meshes(doc: Document, materials: list[Material]) -> list[Mesh]:
    meshes = []
    for mi, entry in enumerate(doc.items("meshes")):
        where = f"meshes[{mi}]"
        prims = []
        for pi, p in enumerate(get_list(doc, entry, "primitives", where)):
            pw = f"{where}.primitives[{pi}]"
            if not isinstance(p, dict):
                doc.fail(f"{pw}: expected an object")
            prim = _primitive(doc, p, pw, materials)
            if prim is not None:
                prims.append(prim)
        meshes.append(Mesh(get_str(doc, entry, "name", where, ""), prims))
    return meshes


def triangulate(indices: np.ndarray, mode: int) -> np.ndarray:
    """(M, 3) triangles of a TRIANGLES, TRIANGLE_STRIP or TRIANGLE_FAN index list."""
    idx = np.asarray(indices).reshape(-1)
    if mode == TRIANGLES:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    n = max(len(idx) - 2, 0)
    i = np.arange(n)
    if mode == TRIANGLE_STRIP:
        odd = i % 2
        return np.stack([idx[i], idx[i + 1 + odd], idx[i + 2 - odd]], axis=1)
    if mode == TRIANGLE_FAN:
        return np.stack([idx[i + 1], idx[i + 2], np.full(n, idx[0] if n else 0)], axis=1)
    raise ValueError(f"not a triangle mode: {mode}")


def face_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Per-triangle cross products, float64, length twice the triangle's area."""
    p = positions.astype(np.float64)
    return np.cross(p[triangles[:, 1]] - p[triangles[:, 0]], p[triangles[:, 2]] - p[triangles[:, 0]])


def smooth_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals; a vertex no triangle with area touches gets +z."""
    acc = _scatter(face_normals(positions, triangles), triangles, len(positions))
    return _normalise(acc, np.array([0.0, 0.0, 1.0])).astype(np.float32)


def generate_tangents(positions: np.ndarray, normals: np.ndarray, uvs: np.ndarray,
                      triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, 4) tangents, the source vertex of each of the K vertices and the triangles in them
    (see the module docstring: a mirror seam's vertices are split, unused vertices dropped)."""
    p = positions.astype(np.float64)
    uv = uvs.astype(np.float64) * np.array([1.0, -1.0])      # v up the image
    t0, t1, t2 = triangles.T
    e1, e2 = p[t1] - p[t0], p[t2] - p[t0]
    d1, d2 = uv[t1] - uv[t0], uv[t2] - uv[t0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-20
    r = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    tan = _normalise((e1 * d2[:, 1:] - e2 * d1[:, 1:]) * r, np.zeros(3))
    bit = _normalise((e2 * d1[:, :1] - e1 * d2[:, :1]) * r, np.zeros(3))
    # each corner joins its vertex's copy for its triangle's handedness; a triangle with no UV
    # area has none and joins the side most of the vertex's other corners are on
    corner_v = triangles.reshape(-1)
    flipped = np.repeat(det < 0, 3)
    usable = np.repeat(ok, 3)
    votes = np.bincount(corner_v, np.where(usable, np.where(flipped, 1.0, -1.0), 0.0), minlength=len(p))
    flipped = np.where(usable, flipped, votes[corner_v] > 0)
    keys, corner_k = np.unique(2 * corner_v + flipped, return_inverse=True)
    source = keys // 2
    n = normals.astype(np.float64)[source]
    # corner angles, the weights
    q = p[triangles]                                          # (M, 3 corners, 3)
    a, b_ = np.roll(q, -1, axis=1) - q, np.roll(q, 1, axis=1) - q
    cos = np.sum(a * b_, axis=2) / np.maximum(np.linalg.norm(a, axis=2) * np.linalg.norm(b_, axis=2), 1e-300)
    angle = np.arccos(np.clip(cos, -1.0, 1.0)).reshape(-1, 1)
    nc = n[corner_k]
    tc, bc = np.repeat(tan, 3, axis=0), np.repeat(bit, 3, axis=0)
    tc = _normalise(tc - nc * np.sum(nc * tc, axis=1, keepdims=True), np.zeros(3)) * angle
    t = _scatter(tc, corner_k[:, None], len(keys))
    b = _scatter(bc * angle, corner_k[:, None], len(keys))
    t = t - n * np.sum(n * t, axis=1, keepdims=True)
    # where no usable triangle gave a direction: any vector perpendicular to the normal
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    fallback = np.cross(n, helper)
    weak = np.linalg.norm(t, axis=1) < 1e-12
    t[weak] = fallback[weak]
    t = _normalise(t, np.array([1.0, 0.0, 0.0]))
    w = np.where(np.sum(np.cross(n, t) * b, axis=1) < 0, -1.0, 1.0)
    return (np.concatenate([t, w[:, None]], axis=1).astype(np.float32), source,
            corner_k.reshape(-1, 3).astype(triangles.dtype))


def _scatter(values: np.ndarray, elements: np.ndarray, n: int) -> np.ndarray:
    """Sum each element's value (a triangle's, or a corner's: one column) onto its vertices."""
    out = np.zeros((n, values.shape[1]))
    for k in range(elements.shape[1]):
        for c in range(values.shape[1]):
            out[:, c] += np.bincount(elements[:, k], values[:, c], minlength=n)
    return out


def _normalise(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    small = n[:, 0] < 1e-20
    out = v / np.where(n < 1e-20, 1.0, n)
    out[small] = fallback
    return out


def _primitive(doc: Document, entry: dict, where: str, materials: list[Material]) -> Primitive | None:
    mode = get_int(doc, entry, "mode", where, default=TRIANGLES, hi=6)
    if mode < TRIANGLES:
        doc.warn(f"{where}: points and lines (mode {mode}) are not drawn")
        return None
    if "targets" in entry:
        doc.warn(f"{where}: morph targets are ignored")
    material = doc.index(entry, "material", "materials", where)
    attributes = get_dict(doc, entry, "attributes", where)
    for name, acc in attributes.items():
        if not isinstance(acc, int) or isinstance(acc, bool):
            doc.fail(f"{where}.attributes.{name}: expected an accessor index")
        if name not in SEMANTICS and not name.startswith("_"):
            doc.warn(f"{where}: attribute {name} is ignored")
    if "POSITION" not in attributes:
        doc.fail(f"{where}.attributes: no POSITION")
    wanted = [s for s in SEMANTICS if s in attributes]
    draco = get_dict(doc, get_dict(doc, entry, "extensions", where), "KHR_draco_mesh_compression",
                     f"{where}.extensions")
    arrays: dict[str, np.ndarray] = {}
    triangles = None
    if draco:
        arrays, triangles = decode_draco(doc, draco, attributes, where)
    for sem in wanted:
        if sem not in arrays:
            types, ctypes, as_float = SEMANTICS[sem]
            acc = doc.index(attributes, sem, "accessors", f"{where}.attributes")
            arrays[sem] = read_accessor(doc, acc, f"{where}.attributes.{sem}", (types, ctypes),
                                        as_float)
    n = len(arrays["POSITION"])
    for sem in wanted:
        if len(arrays[sem]) != n:
            doc.fail(f"{where}.attributes.{sem}: {len(arrays[sem])} elements, POSITION has {n}")
        if not np.all(np.isfinite(arrays[sem])):
            doc.fail(f"{where}.attributes.{sem}: not finite")
    indexed = triangles is not None or "indices" in entry
    if triangles is None:
        if "indices" in entry:
            acc = doc.index(entry, "indices", "accessors", where)
            idx = read_accessor(doc, acc, f"{where}.indices", (("SCALAR",), INDEX_TYPES),
                                as_float=False).reshape(-1).astype(np.int64)
        else:
            idx = np.arange(n, dtype=np.int64)
        triangles = triangulate(idx, mode)
    if triangles.size and int(triangles.max()) >= n:
        doc.fail(f"{where}.indices: index {int(triangles.max())} ≥ the vertex count {n}")
    if "NORMAL" not in arrays and not indexed and mode != TRIANGLES:
        arrays = {k: v[triangles.reshape(-1)] for k, v in arrays.items()}   # unweld for flat
        triangles = np.arange(triangles.size, dtype=np.int64).reshape(-1, 3)
    return _assemble(arrays, triangles, indexed, material, materials)


def _assemble(arrays: dict[str, np.ndarray], triangles: np.ndarray, indexed: bool,
              material: int | None, materials: list[Material]) -> Primitive:
    positions = arrays["POSITION"].astype(np.float32)
    normals = _normals(arrays, positions, triangles, indexed)
    tangents = arrays.get("TANGENT")
    normal_map = materials[material].normal_texture if material is not None else None
    if tangents is not None:
        tangents = tangents.astype(np.float32)
        tangents[:, 3] = np.where(tangents[:, 3] < 0, -1.0, 1.0)
    elif normal_map is not None and arrays.get(f"TEXCOORD_{normal_map.texcoord}") is not None:
        tangents, source, triangles = generate_tangents(positions, normals, arrays[f"TEXCOORD_{normal_map.texcoord}"],
                                                        triangles)
        arrays = {k: v[source] for k, v in arrays.items()}      # the split vertices' copies
        positions, normals = positions[source], normals[source]
    uv = {0: arrays.get("TEXCOORD_0"), 1: arrays.get("TEXCOORD_1")}
    colours = arrays.get("COLOR_0")
    if colours is not None and colours.shape[1] == 3:
        colours = np.concatenate([colours, np.ones((len(colours), 1), colours.dtype)], axis=1)
    joints = arrays.get("JOINTS_0")
    return Primitive(
        positions=positions, normals=normals, tangents=tangents,
        uv0=None if uv[0] is None else uv[0].astype(np.float32),
        uv1=None if uv[1] is None else uv[1].astype(np.float32),
        colours=None if colours is None else colours.astype(np.float32),
        joints=None if joints is None else joints.astype(np.uint16),
        weights=None if "WEIGHTS_0" not in arrays else arrays["WEIGHTS_0"].astype(np.float32),
        indices=triangles.astype(np.uint32), material=material)


def _normals(arrays: dict[str, np.ndarray], positions: np.ndarray, triangles: np.ndarray, indexed: bool) -> np.ndarray:
    if "NORMAL" in arrays:
        return _normalise(arrays["NORMAL"].astype(np.float64), np.array([0.0, 0.0, 1.0])).astype(np.float32)
    if indexed:
        return smooth_normals(positions, triangles)
    per_face = _normalise(face_normals(positions, triangles), np.array([0.0, 0.0, 1.0]))   # flat: every
    normals = np.zeros((len(positions), 3), np.float32)                                   # vertex in one triangle
    normals[triangles.reshape(-1)] = np.repeat(per_face, 3, axis=0)
    return normals
