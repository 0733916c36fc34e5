"""Metallic-roughness materials and their texture references (KHR_texture_transform,
KHR_materials_emissive_strength), with the glTF defaults filled in."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .document import Document, get_bool, get_dict, get_int, get_number, get_numbers, get_str

REPEAT = 10497
WRAP_MODES = (33071, 33648, 10497)              # CLAMP_TO_EDGE, MIRRORED_REPEAT, REPEAT
MAG_FILTERS = (9728, 9729)                      # NEAREST, LINEAR
MIN_FILTERS = (9728, 9729, 9984, 9985, 9986, 9987)


@dataclass
class TextureRef:
    """A texture as a material uses it: which image, which UV set, how it is sampled."""

    image: int
    texcoord: int = 0
    uv_transform: np.ndarray = field(default_factory=lambda: np.eye(3))  # uv' = M @ [u, v, 1]
    wrap_s: int = REPEAT
    wrap_t: int = REPEAT
    mag_filter: int | None = None
    min_filter: int | None = None


@dataclass
class Material:
    name: str = ""
    base_color_factor: np.ndarray = field(default_factory=lambda: np.ones(4))    # linear RGBA
    metallic_factor: float = 1.0
    roughness_factor: float = 1.0
    emissive_factor: np.ndarray = field(default_factory=lambda: np.zeros(3))     # × strength
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float = 0.5
    double_sided: bool = False
    normal_scale: float = 1.0
    occlusion_strength: float = 1.0
    base_color_texture: TextureRef | None = None
    metallic_roughness_texture: TextureRef | None = None
    normal_texture: TextureRef | None = None
    occlusion_texture: TextureRef | None = None
    emissive_texture: TextureRef | None = None


def default_material() -> Material:
    """The spec's material for primitives without one."""
    return Material(name="default")


def uv_transform_matrix(offset=(0.0, 0.0), rotation: float = 0.0, scale=(1.0, 1.0)) -> np.ndarray:
    """KHR_texture_transform as a 3×3 matrix: translation · rotation · scale, the extension's
    reference GLSL (its column-major ``mat3(cos, sin, 0, −sin, cos, 0, …)``) written row-major."""
    c, s = math.cos(rotation), math.sin(rotation)
    t = np.array([[1.0, 0.0, offset[0]], [0.0, 1.0, offset[1]], [0.0, 0.0, 1.0]])
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return t @ r @ np.diag([scale[0], scale[1], 1.0])


def read_materials(doc: Document) -> list[Material]:
    return [_material(doc, i, m) for i, m in enumerate(doc.items("materials"))]


def _material(doc: Document, i: int, entry: dict) -> Material:
    where = f"materials[{i}]"
    pbr = get_dict(doc, entry, "pbrMetallicRoughness", where)
    pw = f"{where}.pbrMetallicRoughness"
    ext = get_dict(doc, entry, "extensions", where)
    emissive = np.array(get_numbers(doc, entry, "emissiveFactor", where, 3, [0.0, 0.0, 0.0]))
    strength = ext.get("KHR_materials_emissive_strength")
    if isinstance(strength, dict):
        emissive = emissive * get_number(doc, strength, "emissiveStrength",
                                         f"{where}.extensions.KHR_materials_emissive_strength",
                                         1.0, lo=0.0)
    alpha_mode = get_str(doc, entry, "alphaMode", where, "OPAQUE")
    if alpha_mode not in ("OPAQUE", "MASK", "BLEND"):
        doc.fail(f"{where}.alphaMode: {alpha_mode!r} is not OPAQUE, MASK or BLEND")
    normal = get_dict(doc, entry, "normalTexture", where)
    occlusion = get_dict(doc, entry, "occlusionTexture", where)
    return Material(
        name=get_str(doc, entry, "name", where, ""),
        base_color_factor=np.array(get_numbers(doc, pbr, "baseColorFactor", pw, 4, [1.0] * 4)),
        metallic_factor=get_number(doc, pbr, "metallicFactor", pw, 1.0, 0.0, 1.0),
        roughness_factor=get_number(doc, pbr, "roughnessFactor", pw, 1.0, 0.0, 1.0),
        emissive_factor=emissive,
        alpha_mode=alpha_mode,
        alpha_cutoff=get_number(doc, entry, "alphaCutoff", where, 0.5, lo=0.0),
        double_sided=get_bool(doc, entry, "doubleSided", where, False),
        normal_scale=get_number(doc, normal, "scale", f"{where}.normalTexture", 1.0),
        occlusion_strength=get_number(doc, occlusion, "strength", f"{where}.occlusionTexture",
                                      1.0, 0.0, 1.0),
        base_color_texture=_texture_ref(doc, pbr, "baseColorTexture", pw),
        metallic_roughness_texture=_texture_ref(doc, pbr, "metallicRoughnessTexture", pw),
        normal_texture=_texture_ref(doc, entry, "normalTexture", where),
        occlusion_texture=_texture_ref(doc, entry, "occlusionTexture", where),
        emissive_texture=_texture_ref(doc, entry, "emissiveTexture", where),
    )


def _texture_ref(doc: Document, owner: dict, key: str, where: str) -> TextureRef | None:
    if key not in owner:
        return None
    info = get_dict(doc, owner, key, where)
    where = f"{where}.{key}"
    tex_index = doc.index(info, "index", "textures", where, required=True)
    texture = doc.items("textures")[tex_index]
    tw = f"textures[{tex_index}]"
    image = doc.index(texture, "source", "images", tw)
    if image is None:
        doc.warn(f"{tw} has no PNG/JPEG source (only an extension's): {where} is ignored")
        return None
    texcoord = get_int(doc, info, "texCoord", where, default=0)
    transform = np.eye(3)
    tt = get_dict(doc, info, "extensions", where).get("KHR_texture_transform")
    if isinstance(tt, dict):
        ttw = f"{where}.extensions.KHR_texture_transform"
        transform = uv_transform_matrix(get_numbers(doc, tt, "offset", ttw, 2, [0.0, 0.0]),
                                        get_number(doc, tt, "rotation", ttw, 0.0),
                                        get_numbers(doc, tt, "scale", ttw, 2, [1.0, 1.0]))
        texcoord = get_int(doc, tt, "texCoord", ttw, default=texcoord)
    if texcoord > 1:
        doc.warn(f"{where}: TEXCOORD_{texcoord} is not supported, TEXCOORD_0 is used")
        texcoord = 0
    sampler = {}
    s_index = doc.index(texture, "sampler", "samplers", tw)
    if s_index is not None:
        sampler = doc.items("samplers")[s_index]
    sw = f"samplers[{s_index}]"
    ref = TextureRef(image=image, texcoord=texcoord, uv_transform=transform,
                     wrap_s=get_int(doc, sampler, "wrapS", sw, default=REPEAT),
                     wrap_t=get_int(doc, sampler, "wrapT", sw, default=REPEAT),
                     mag_filter=get_int(doc, sampler, "magFilter", sw, default=None),
                     min_filter=get_int(doc, sampler, "minFilter", sw, default=None))
    for name, value, allowed in (("wrapS", ref.wrap_s, WRAP_MODES), ("wrapT", ref.wrap_t, WRAP_MODES),
                                 ("magFilter", ref.mag_filter, MAG_FILTERS + (None,)),
                                 ("minFilter", ref.min_filter, MIN_FILTERS + (None,))):
        if value not in allowed:
            doc.fail(f"{sw}.{name}: {value} is not a valid GL enum here")
    return ref
