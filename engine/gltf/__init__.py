"""A headless glTF 2.0 reader (.glb and .gltf): plain numpy arrays for the renderer and the
scene commands, every malformed or unsafe file one ``GltfError`` line (see docs/architecture.md,
"glTF")."""
from .animation import Animation, Channel, sample_channel
from .asset import DrawItem, GltfAsset
from .document import GltfError, GltfLimits
from .load import load_gltf
from .materials import Material, TextureRef, default_material, uv_transform_matrix
from .meshes import Mesh, Primitive, generate_tangents, smooth_normals, triangulate
from .nodes import Node
from .skins import Skin

__all__ = [name for name in dir() if not name.startswith("_")]
