"""``load_gltf``: a .glb or .gltf file to a ``GltfAsset``, every failure one ``GltfError``."""
from __future__ import annotations

import os
import struct
from pathlib import Path

from .animation import read_animations
from .asset import GltfAsset
from .document import Document, GltfError, GltfLimits, read_document
from .images import read_images
from .materials import read_materials
from .meshes import read_meshes
from .nodes import build_hierarchy, read_nodes, scene_roots
from .skins import read_skins


def load_gltf(path: str | os.PathLike, limits: GltfLimits | None = None) -> GltfAsset:
    """Read a model; its external files must lie in its folder. Raises ``GltfError``."""
    doc = read_document(path, limits or GltfLimits())
    try:
        return _build(doc)
    except GltfError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, OverflowError, struct.error,
            MemoryError) as exc:
        # a check this reader lacks: still one line naming the file, never a traceback
        detail = f"{type(exc).__name__}: {exc}".splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise GltfError(f"malformed glTF ({detail})", doc.path) from exc


def _build(doc: Document) -> GltfAsset:
    materials = read_materials(doc)
    used = {ref.image for m in materials for ref in (
        m.base_color_texture, m.metallic_roughness_texture, m.normal_texture,
        m.occlusion_texture, m.emissive_texture) if ref is not None}
    images = read_images(doc, used)
    meshes = read_meshes(doc, materials)
    nodes = read_nodes(doc)
    hierarchy = build_hierarchy(doc, nodes)
    roots = scene_roots(doc, hierarchy)
    skins = read_skins(doc, len(nodes))
    animations = read_animations(doc, len(nodes))
    for i, node in enumerate(nodes):
        if node.skin is None or node.mesh is None:
            continue
        n_joints = len(skins[node.skin].joints)
        for p, prim in enumerate(meshes[node.mesh].primitives):
            if prim.joints is not None and prim.joints.size and int(prim.joints.max()) >= n_joints:
                doc.fail(f"meshes[{node.mesh}].primitives[{p}].attributes.JOINTS_0: joint "
                         f"{int(prim.joints.max())} ≥ the {n_joints} joints of skins[{node.skin}] "
                         f"(nodes[{i}])")
    return GltfAsset(path=Path(doc.path), nodes=nodes, scene_roots=roots, meshes=meshes,
                     materials=materials, images=images, animations=animations, skins=skins,
                     hierarchy=hierarchy, warnings=doc.warnings)
