"""Physically based shading: a white diffuse object under a uniform probe returns the probe's
radiance (and encodes like the footage would), a mirror reflects the probe the right way, the
material inputs (sRGB / linear textures, UV sets and transforms, vertex colours, alpha modes,
double-sided, normal maps, overrides) and GPU skinning, the key lights, the split-sum table."""
import numpy as np

from gl_skip import gl
from render_inputs import emissive_material, env_probe, mesh_asset, primitive, quad, translation, uv_sphere

from panocomp.engine.geometry import pixel_grid_bearings
from panocomp.engine.gltf import Material, Node, Skin, TextureRef, uv_transform_matrix
from panocomp.engine.gltf.nodes import Hierarchy
from panocomp.engine.colour import srgb_eotf

FOV, SIZE = 1.0, 48
FACING_CAMERA = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], np.float64)  # +y → +z


def uniform_probe(radiance, position=(0.0, 0.0, 0.0)):
    return env_probe(np.full((32, 64, 3), radiance, np.float32), position)


def view(renderer, asset_or_handle, model=None, probe=None, lights=(), style=None, size=SIZE):
    """Perspective render looking along −z from the origin; the object at ``model`` (default 2 m ahead)."""
    from panocomp.engine.render import FrameScene, ObjectDraw, ObjectStyle, ProbeSet

    handle = asset_or_handle if hasattr(asset_or_handle, "primitives") else renderer.load_asset(asset_or_handle)
    model = translation(0, 0, -2.0) if model is None else model
    scene = FrameScene([ObjectDraw(handle, model, style or ObjectStyle())], rotation=np.eye(3), centre=np.zeros(3),
                       probes=None if probe is None else ProbeSet([probe]), lights=list(lights))
    return renderer.render_perspective(scene, 0.0, 0.0, FOV, size, size)


def centre(img, r=3):
    c = img.shape[0] // 2
    return img[c - r:c + r, c - r:c + r].reshape(-1, 4).mean(axis=0)


def white_diffuse(**kw):
    return Material(base_color_factor=np.ones(4), metallic_factor=0.0, roughness_factor=1.0, **kw)


def facing_quad(material=0, size=2.0, **extra):
    return primitive(quad(size), material, **extra)


@gl
def test_white_diffuse_under_a_uniform_probe_renders_its_radiance(renderer):
    from panocomp.engine.render import composite_over, encode_like_footage

    L = 0.35
    img = view(renderer, mesh_asset([primitive(uv_sphere(0.6))], [white_diffuse()]), probe=uniform_probe(L))
    covered = img[..., 3] > 0.999
    assert covered.sum() > 200
    # irradiance πL, albedo/π: L at every normal, specular energy included (it is compensated)
    assert np.allclose(img[covered, :3], L, rtol=0.03)
    wall = np.full((SIZE, SIZE, 3), encode_like_footage(np.full(3, L))[0], np.uint8)
    black = np.zeros_like(wall)
    encoded = composite_over(img, black)
    assert np.all(np.abs(encoded[covered].astype(int) - wall[covered].astype(int)) <= 2)


@gl
def test_mirror_sphere_reflects_the_probe_in_the_expected_direction(renderer):
    env = np.full((64, 128, 3), 0.1, np.float32)
    d = pixel_grid_bearings(128, 64)
    env[d[..., 2] > 0.9] = (1.0, 0.0, 0.0)     # behind the camera (+z): red
    env[d[..., 1] > 0.9] = (0.0, 1.0, 0.0)     # the zenith: green
    mirror = Material(base_color_factor=np.ones(4), metallic_factor=1.0, roughness_factor=0.0)
    img = view(renderer, mesh_asset([primitive(uv_sphere(0.8, 24, 48))], [mirror]), probe=env_probe(env, levels=4,
                                                                                                   base_width=128))
    # the sphere's middle faces the camera: it reflects what is behind the camera
    r, g, b, a = centre(img, 2)
    assert a > 0.99 and r > 0.8 and g < 0.1 and b < 0.1
    # near its top the normal tilts up by ~67°: the reflection (2 × 67° ≈ 135° from the view ray) is the zenith
    col = SIZE // 2
    rows = np.nonzero(img[:, col, 3] > 0.99)[0]
    top = img[rows[0] + 1, col]
    assert top[1] > 0.5 and top[0] < 0.2


@gl
def test_same_material_flat_under_a_mirror_override(renderer):
    from panocomp.engine.render import ObjectStyle

    env = np.full((64, 128, 3), 0.1, np.float32)
    env[pixel_grid_bearings(128, 64)[..., 2] > 0.97] = (0.0, 0.0, 1.0)    # a small blue patch behind the camera
    asset = mesh_asset([primitive(uv_sphere(0.8))], [white_diffuse()])
    probe = env_probe(env, base_width=128)
    plain = centre(view(renderer, asset, probe=probe), 1)
    shiny = centre(view(renderer, asset, probe=probe, style=ObjectStyle(metallic=1.0, roughness=0.0,
                                                                         tint=(0.5, 0.5, 1.0))), 1)
    assert plain[2] < 0.3 and shiny[2] > 0.8 and shiny[0] < 0.1


def _image(code_rgba, w=1, h=1):
    return np.tile(np.array(code_rgba, np.uint8), (h, w, 1))


@gl
def test_srgb_slots_decode_as_srgb_and_data_slots_as_linear(renderer):
    # emissive: sRGB-decoded (code 188 → 0.503); no probe, no light: radiance is the emission alone
    mat = Material(base_color_factor=np.array([0, 0, 0, 1.0]), emissive_factor=np.ones(3),
                   emissive_texture=TextureRef(0))
    px = centre(view(renderer, mesh_asset([facing_quad()], [mat], [_image([188, 188, 188, 255])]),
                     model=translation(0, 0, -2) @ FACING_CAMERA))
    assert np.allclose(px[:3], srgb_eotf(188 / 255), atol=0.01)
    # occlusion: linear data (code 128 → 0.502, not 0.216) scales the probe light
    mat = white_diffuse(occlusion_texture=TextureRef(0))
    px = centre(view(renderer, mesh_asset([facing_quad()], [mat], [_image([128, 128, 128, 255])]),
                     model=translation(0, 0, -2) @ FACING_CAMERA, probe=uniform_probe(1.0)))
    assert np.allclose(px[:3], 128 / 255, atol=0.02)


@gl
def test_second_uv_set_and_texture_transform(renderer):
    img = _image([0, 0, 0, 255], 8, 1)
    img[0, 4:] = 255                                    # left half black, right half white
    n = 4
    uv0 = np.tile([[0.25, 0.5]], (n, 1)).astype(np.float32)
    uv1 = np.tile([[0.75, 0.5]], (n, 1)).astype(np.float32)
    base = dict(base_color_factor=np.array([0, 0, 0, 1.0]), emissive_factor=np.ones(3))
    model = translation(0, 0, -2) @ FACING_CAMERA

    def emitted(ref):
        prim = facing_quad(uv0=uv0, uv1=uv1)
        return centre(view(renderer, mesh_asset([prim], [Material(**base, emissive_texture=ref)], [img]),
                           model=model))[0]

    assert emitted(TextureRef(0, texcoord=0)) < 0.01
    assert emitted(TextureRef(0, texcoord=1)) > 0.99
    assert emitted(TextureRef(0, texcoord=1, uv_transform=uv_transform_matrix(offset=(-0.5, 0.0)))) < 0.01


@gl
def test_vertex_colours_and_tint_multiply_the_base_colour(renderer):
    from panocomp.engine.render import ObjectStyle

    red = np.tile([[1.0, 0.0, 0.0, 1.0]], (4, 1)).astype(np.float32)
    asset = mesh_asset([facing_quad(colours=red)], [white_diffuse()])
    model = translation(0, 0, -2) @ FACING_CAMERA
    px = centre(view(renderer, asset, model=model, probe=uniform_probe(1.0)))
    assert px[0] > 0.95 and px[1] < 0.1
    asset = mesh_asset([facing_quad()], [white_diffuse()])
    px = centre(view(renderer, asset, model=model, probe=uniform_probe(1.0), style=ObjectStyle(tint=(0.0, 1.0, 0.0))))
    assert px[1] > 0.95 and px[0] < 0.1


def _glow(alpha_mode, alpha, rgb, **kw):
    return Material(base_color_factor=np.array([0, 0, 0, alpha]), emissive_factor=np.asarray(rgb, float),
                    alpha_mode=alpha_mode, **kw)


@gl
def test_alpha_modes(renderer):
    model = translation(0, 0, -2) @ FACING_CAMERA
    assert centre(view(renderer, mesh_asset([facing_quad()], [_glow("MASK", 0.3, (1, 1, 1))]), model=model))[3] == 0
    assert centre(view(renderer, mesh_asset([facing_quad()], [_glow("MASK", 0.7, (1, 1, 1))]), model=model))[3] == 1
    assert centre(view(renderer, mesh_asset([facing_quad()], [_glow("OPAQUE", 0.3, (1, 1, 1))]), model=model))[3] == 1
    # blended: premultiplied coverage; the near red pane over the far green one whatever the list order
    from panocomp.engine.render import FrameScene, ObjectDraw

    far = renderer.load_asset(mesh_asset([facing_quad()], [_glow("BLEND", 0.5, (0, 1, 0))]))
    near = renderer.load_asset(mesh_asset([facing_quad()], [_glow("BLEND", 0.5, (1, 0, 0))]))
    for order in ([near, far], [far, near]):
        objs = [ObjectDraw(h, translation(0, 0, -1.5 if h is near else -3.0) @ FACING_CAMERA) for h in order]
        img = renderer.render_perspective(FrameScene(objs, np.eye(3), np.zeros(3)), 0.0, 0.0, FOV, SIZE, SIZE)
        assert np.allclose(centre(img), [0.5, 0.25, 0.0, 0.75], atol=1e-3)


@gl
def test_single_sided_faces_are_culled_double_sided_drawn(renderer):
    away = translation(0, 0, -2) @ FACING_CAMERA @ np.diag([1.0, -1.0, -1.0, 1.0])   # its front faces −z
    assert centre(view(renderer, mesh_asset([facing_quad()], [_glow("OPAQUE", 1, (1, 1, 1))]), model=away))[3] == 0
    two = _glow("OPAQUE", 1, (1, 1, 1), double_sided=True)
    assert centre(view(renderer, mesh_asset([facing_quad()], [two]), model=away))[3] == 1


@gl
def test_normal_map_tilts_the_shading_normal(renderer):
    from panocomp.engine.render import DirectionalLight

    sun = DirectionalLight(direction=np.array([1.0, 0.0, 0.0]), irradiance=np.full(3, np.pi))   # grazing
    tangents = np.tile([[1.0, 0.0, 0.0, 1.0]], (4, 1)).astype(np.float32)
    model = translation(0, 0, -2) @ FACING_CAMERA
    flat = white_diffuse(normal_texture=TextureRef(0))
    lit = []
    for code in ([128, 128, 255, 255], [218, 128, 218, 255]):     # straight up; tilted towards +x (tangent)
        asset = mesh_asset([facing_quad(tangents=tangents)], [flat], [_image(code)])
        lit.append(centre(view(renderer, asset, model=model, lights=[sun]))[0])
    assert lit[0] < 0.02 and lit[1] > 0.3


@gl
def test_sun_and_lamp_light_a_white_plane(renderer):
    from panocomp.engine.render import DirectionalLight, PointLight

    model = translation(0, 0, -2) @ FACING_CAMERA      # the quad's normal points at the camera (+z)
    asset = mesh_asset([facing_quad()], [white_diffuse()])
    # E = π at normal incidence on albedo 1: radiance 1 (Fresnel moves a little of it into the highlight)
    sun = DirectionalLight(direction=np.array([0.0, 0.0, 1.0]), irradiance=np.full(3, np.pi))
    assert np.allclose(centre(view(renderer, asset, model=model, lights=[sun]))[:3], 1.0, atol=0.08)
    lamp = PointLight(position=np.array([0.0, 0.0, -1.0]), intensity=np.full(3, np.pi))   # 1 m in front
    assert np.allclose(centre(view(renderer, asset, model=model, lights=[lamp]))[:3], 1.0, atol=0.08)
    far_lamp = PointLight(position=np.array([0.0, 0.0, 0.0]), intensity=np.full(3, np.pi))  # 2 m: a quarter
    assert np.allclose(centre(view(renderer, asset, model=model, lights=[far_lamp]))[:3], 0.25, atol=0.03)


@gl
def test_skinned_mesh_follows_its_joint_on_the_gpu(renderer):
    from panocomp.engine.gltf import GltfAsset, Mesh

    pos, nrm, uv, idx = uv_sphere(0.2)
    n = len(pos)
    prim = primitive((pos, nrm, uv, idx), 0, joints=np.tile([[1, 0, 0, 0]], (n, 1)).astype(np.uint16),
                     weights=np.tile([[1.0, 0, 0, 0]], (n, 1)).astype(np.float32))
    joint_shift = np.array([0.5, 0.0, 0.0])

    def asset(shift):
        nodes = [Node(name="skinned", mesh=0, skin=0, children=[1, 2]), Node(name="root"),
                 Node(name="bone", translation=np.asarray(shift, float))]
        return GltfAsset(path=None, nodes=nodes, scene_roots=[0], meshes=[Mesh("m", [prim])],
                         materials=[emissive_material()], images=[], animations=[],
                         skins=[Skin("s", [1, 2], np.tile(np.eye(4), (2, 1, 1)), None)],
                         hierarchy=Hierarchy(parents=np.array([-1, 0, 0]), levels=[np.array([0]), np.array([1, 2])]))

    def centroid_x(img):
        a = img[..., 3]
        return np.average(np.arange(SIZE) + 0.5, weights=a.sum(axis=0))

    x0 = centroid_x(view(renderer, asset([0.0, 0, 0])))
    x1 = centroid_x(view(renderer, asset(joint_shift)))
    px_per_m = SIZE / 2 / np.tan(FOV / 2) / 2.0           # at 2 m
    assert abs(x0 - SIZE / 2) < 0.2
    assert abs((x1 - x0) - joint_shift[0] * px_per_m) < 0.5


def test_split_sum_table_corners_and_a_numeric_integral():
    from panocomp.engine.render import split_sum_lut
    from panocomp.engine.render.brdf_lut import LUT_SIZE, smith_ggx_correlated

    lut = split_sum_lut()
    assert lut.shape == (LUT_SIZE, LUT_SIZE, 2)
    a, b = lut[0, -1]              # smooth, head-on: a mirror reflects everything, Fresnel F0
    assert abs(a - 1.0) < 0.01 and b < 0.01
    a, b = lut[0, 0]               # smooth, grazing: still lossless, most of it Fresnel
    nv = 0.5 / LUT_SIZE
    assert abs(a + b - 1.0) < 0.01 and abs(b - (1 - nv) ** 5) < 0.02
    # mid-range texels against a deterministic quadrature over the hemisphere
    for i, j in ((15, 15), (5, 20), (28, 28)):
        nv, r = (i + 0.5) / LUT_SIZE, (j + 0.5) / LUT_SIZE
        alpha = r * r
        n = 600
        th = (np.arange(n) + 0.5) / n * np.pi / 2
        ph = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi
        t, p = np.meshgrid(th, ph, indexing="ij")
        l = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)
        v = np.array([np.sqrt(1 - nv * nv), 0.0, nv])
        h = l + v
        h /= np.linalg.norm(h, axis=-1, keepdims=True)
        d = alpha**2 / (np.pi * (h[..., 2] ** 2 * (alpha**2 - 1) + 1) ** 2)
        f = d * smith_ggx_correlated(nv, l[..., 2], alpha) * l[..., 2] * np.sin(t) * (np.pi / 2 / n) * (np.pi / n)
        fc = (1 - h @ v) ** 5
        assert np.allclose(lut[j, i], [(f * (1 - fc)).sum(), (f * fc).sum()], atol=0.01)


def test_split_sum_table_is_cached(tmp_path):
    from panocomp.engine.render import load_split_sum_lut

    first = load_split_sum_lut(tmp_path)
    assert len(list(tmp_path.iterdir())) == 1
    assert np.array_equal(load_split_sum_lut(tmp_path), first)
