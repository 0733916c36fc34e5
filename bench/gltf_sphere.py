"""A UV sphere as a GLB file, for the compositing benchmark's markers and mirror ball."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np


def write_sphere_glb(path: Path, emissive=(0.0, 0.0, 0.0), base=(1.0, 1.0, 1.0), metallic: float = 0.0,
                     roughness: float = 1.0, rings: int = 24, segments: int = 48) -> Path:
    """A unit UV sphere as a one-mesh GLB (smooth normals, one metallic-roughness material)."""
    theta = np.linspace(0.0, np.pi, rings + 1)[:, None]
    phi = np.linspace(0.0, 2.0 * np.pi, segments + 1)[None, :]
    pos = np.stack(np.broadcast_arrays(np.sin(theta) * np.cos(phi), np.cos(theta), -np.sin(theta) * np.sin(phi)),
                   -1).reshape(-1, 3).astype(np.float32)
    k = np.arange(rings)[:, None] * (segments + 1) + np.arange(segments)[None, :]
    a, b, c, d = k, k + segments + 1, k + segments + 2, k + 1          # counter-clockwise seen from outside
    idx = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    tri = pos[idx]
    outward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(1))
    idx = idx[np.abs(outward) > 1e-12].astype(np.uint32)                # drop the poles' empty triangles
    assert np.all(np.einsum("ij,ij->i", np.cross(pos[idx[:, 1]] - pos[idx[:, 0]], pos[idx[:, 2]] - pos[idx[:, 0]]),
                            pos[idx].mean(1)) > 0)
    blobs = [pos.tobytes(), pos.tobytes(), idx.tobytes()]               # positions, normals (= positions), indices
    offsets = np.cumsum([0] + [len(x) for x in blobs])
    doc = {
        "asset": {"version": "2.0", "generator": "bench/render.py"},
        "buffers": [{"byteLength": int(offsets[-1])}],
        "bufferViews": [{"buffer": 0, "byteOffset": int(offsets[i]), "byteLength": len(blobs[i]),
                         "target": 34963 if i == 2 else 34962} for i in range(3)],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
                       "min": pos.min(0).tolist(), "max": pos.max(0).tolist()},
                      {"bufferView": 1, "componentType": 5126, "count": len(pos), "type": "VEC3"},
                      {"bufferView": 2, "componentType": 5125, "count": int(idx.size), "type": "SCALAR"}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [*map(float, base), 1.0],
                                                "metallicFactor": float(metallic), "roughnessFactor": float(roughness)},
                       "emissiveFactor": [float(x) for x in emissive]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "material": 0}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0,
    }
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary = b"".join(blobs)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(binary), 0x004E4942) + binary
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return path
