"""Meshes, assets and probes built in numpy for the renderer's tests (no model files needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from panocomp.engine.gltf import GltfAsset, Material, Mesh, Node, Primitive
from panocomp.engine.gltf.nodes import Hierarchy
from panocomp.engine.render import Probe


def uv_sphere(radius: float = 1.0, rings: int = 16, segments: int = 32):
    """(positions, normals, uv, indices) of a sphere at the origin, counter-clockwise outside."""
    th = np.linspace(0.0, np.pi, rings + 1)
    ph = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    t, p = np.meshgrid(th, ph, indexing="ij")
    n = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], axis=-1).reshape(-1, 3)
    uv = np.stack([p / (2 * np.pi), t / np.pi], axis=-1).reshape(-1, 2)
    idx = []
    for i in range(rings):
        for j in range(segments):
            a, b = i * (segments + 1) + j, (i + 1) * (segments + 1) + j
            idx += [[a, b, a + 1], [a + 1, b, b + 1]]
    return (radius * n).astype(np.float32), n.astype(np.float32), uv.astype(np.float32), np.array(idx, np.uint32)


def quad(size: float = 1.0):
    """A square in the x–z plane facing +y (positions, normals, uv, indices)."""
    h = 0.5 * size
    pos = np.array([[-h, 0, -h], [-h, 0, h], [h, 0, h], [h, 0, -h]], np.float32)
    nrm = np.tile(np.array([[0, 1, 0]], np.float32), (4, 1))
    uv = np.array([[0, 0], [0, 1], [1, 1], [1, 0]], np.float32)
    return pos, nrm, uv, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)


def primitive(mesh, material: int | None = 0, **extra) -> Primitive:
    pos, nrm, uv, idx = mesh
    fields = dict(positions=pos, normals=nrm, tangents=None, uv0=uv, uv1=None, colours=None, joints=None,
                  weights=None, indices=idx, material=material)
    fields.update(extra)
    return Primitive(**fields)


def mesh_asset(primitives: list[Primitive], materials: list[Material] | None = None,
               images: list[np.ndarray] | None = None) -> GltfAsset:
    """An asset of one node drawing one mesh."""
    return GltfAsset(path=Path("test.glb"), nodes=[Node(name="n", mesh=0)], scene_roots=[0],
                     meshes=[Mesh("m", primitives)], materials=materials if materials is not None else [Material()],
                     images=images or [], animations=[], skins=[],
                     hierarchy=Hierarchy(parents=np.array([-1]), levels=[np.array([0])]))


def emissive_material(rgb=(1.0, 1.0, 1.0)) -> Material:
    """Black, rough, glowing ``rgb``: its radiance is exactly that whatever the light."""
    return Material(base_color_factor=np.array([0.0, 0.0, 0.0, 1.0]), metallic_factor=0.0,
                    roughness_factor=1.0, emissive_factor=np.asarray(rgb, np.float64))


def env_probe(env: np.ndarray, position=(0.0, 0.0, 0.0), levels: int = 4, base_width: int = 64) -> Probe:
    """A probe of an equirect map, prefiltered like the light stage does (lighting.prefilter, lighting.sh)."""
    from panocomp.lighting.prefilter import prefilter_ggx
    from panocomp.lighting.sh import project_sh9

    chain = prefilter_ggx(env, levels=levels, base_width=base_width)
    return Probe(position=np.asarray(position, np.float64), sh9=project_sh9(chain.mips[0]),
                 mips=tuple(chain.mips), roughness=np.asarray(chain.roughness))


def translation(x, y, z, scale: float = 1.0) -> np.ndarray:
    m = np.diag([scale, scale, scale, 1.0])
    m[:3, 3] = (x, y, z)
    return m
