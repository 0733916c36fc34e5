"""The camera response (engine.camera_response): every curve inverts exactly on the 256 codes and
puts the clip at 1; measured responses from files are checked and named in errors; the project
setting picks one (auto from the video's transfer tag) and keys the light stage; the HDR recovery
maps unclipped pixels by the camera's own curve; the compositor mixes light in it, on the GPU as
on the CPU."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gl_skip import gl
from synthetic_inputs import bracketed_photos

from panocomp.engine.camera_response import SRGB, parse_response, read_response_file
from panocomp.engine.colour import srgb_eotf
from panocomp.engine.errors import InputError

CURVES = ["srgb", "rec709", "hlg", "pq", "gamma:2.2", "gamma:1", "shoulder:16"]
CODES = np.repeat(np.arange(256, dtype=np.uint8)[:, None], 3, axis=1)


@pytest.mark.parametrize("spec", CURVES)
def test_every_curve_rises_puts_the_clip_at_one_and_inverts_on_the_codes(spec):
    r = parse_response(spec)
    lin = r.decode_codes(CODES)
    assert lin[0, 0] == 0.0 and lin[-1, 0] == pytest.approx(1.0)
    assert np.all(np.diff(lin[:, 0]) > 0)
    assert np.array_equal(r.encode_codes(lin), CODES)
    assert np.array_equal(r.encode_codes(np.full((1, 3), 5.0)), [[255, 255, 255]])   # above the clip


def test_the_curves_are_the_standards():
    np.testing.assert_allclose(SRGB.table[:, 0], srgb_eotf(np.arange(256) / 255.0))
    rec709 = parse_response("rec709")
    assert rec709.encode(np.full(3, 0.01))[0] == pytest.approx(0.045) and rec709.encode(np.full(3, 0.5))[0] == \
        pytest.approx(1.099 * 0.5 ** 0.45 - 0.099)
    assert parse_response("hlg").decode(np.full(3, 0.5))[0] == pytest.approx(1 / 12, rel=2e-3)   # BT.2100
    np.testing.assert_allclose(parse_response("gamma:2.2").decode(np.full(3, 0.5)), 0.5 ** 2.2)
    # the shoulder: sRGB's shadows (x ≪ 1) scaled by 1 / W, the clip reached at W times sRGB's
    sh = parse_response("shoulder:16")
    assert sh.decode(np.full(3, 0.02))[0] * 16 == pytest.approx(srgb_eotf(0.02), rel=0.01)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(["gamma", "shoulder"]), value=st.floats(1.01, 4.9))
def test_parametric_curves_invert_for_any_parameter(kind, value):
    r = parse_response(f"{kind}:{value}")
    x = np.linspace(0.0, 1.0, 101)[:, None].repeat(3, axis=1)
    np.testing.assert_allclose(r.decode(r.encode(x)), x, atol=1e-9)
    assert np.all(np.isfinite(r.table)) and np.all(np.diff(r.table[:, 0]) > 0)


def test_auto_follows_the_video_transfer_tag():
    assert parse_response("auto").name == "srgb"
    assert parse_response("auto", transfer="bt709").name == "srgb"      # the usual tag: displayed as sRGB
    assert parse_response("auto", transfer="arib-std-b67").name == "hlg"
    assert parse_response("auto", transfer="smpte2084").name == "pq"
    assert parse_response("auto", transfer="linear").name == "gamma:1"


@pytest.mark.parametrize("spec, message", [("sepia", "not a curve"), ("gamma:9", "0.2–5"),
                                           ("shoulder:0.5", "white point")])
def test_an_unknown_curve_is_refused_with_the_choices(spec, message):
    with pytest.raises(InputError, match=message):
        parse_response(spec)


def test_a_measured_response_file_per_channel(tmp_path):
    codes = np.arange(256) / 255.0
    rows = np.stack([codes ** 2.0, codes ** 2.2, codes ** 2.4], axis=1) * 7.0     # any scale
    path = tmp_path / "debevec.csv"
    path.write_text("# code → light, r g b\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in rows))
    r = parse_response("debevec.csv", root=tmp_path)
    assert r.name == "debevec.csv" and not r.grey
    np.testing.assert_allclose(r.table[128], [(128 / 255) ** g for g in (2.0, 2.2, 2.4)], rtol=1e-6)
    assert np.array_equal(r.encode_codes(r.decode_codes(CODES)), CODES)
    cube = tmp_path / "camera.cube"
    cube.write_text("TITLE \"log to linear\"\nLUT_1D_SIZE 5\n" +
                    "\n".join(f"{v} {v} {v}" for v in np.linspace(0, 1, 5) ** 3))
    c = read_response_file(cube)
    assert c.grey and c.decode(np.array([0.5]))[0] == pytest.approx(0.5 ** 3, rel=0.01)   # resampled to 256 codes


@pytest.mark.parametrize("text, message", [
    ("1\n2\n3\n", "256 rows"),
    ("\n".join(str(v) for v in np.linspace(1, 0, 256)), "falls"),
    ("\n".join(["nan"] + [str(v) for v in np.linspace(0, 1, 255)]), "NaN"),
    ("\n".join(["0"] * 256), "flat"),
    ("\n".join(["0 1"] * 256), "1 or 3 values"),
    ("LUT_3D_SIZE 2\n" + "0 0 0\n" * 8, "3D LUT"),
])
def test_a_bad_response_file_is_named_with_its_problem(tmp_path, text, message):
    path = tmp_path / ("bad.cube" if "LUT_3D" in text else "bad.csv")
    path.write_text(text)
    with pytest.raises(InputError, match=message) as err:
        read_response_file(path)
    assert str(path) in str(err.value)
    with pytest.raises(InputError, match="not found"):
        read_response_file(tmp_path / "missing.csv")


def test_the_setting_is_checked_and_keys_the_light_stage(tmp_path):
    from scene_inputs import make_project

    from panocomp.app.pipeline.stage_inputs import camera_response, light_params
    project = make_project(tmp_path)
    assert camera_response(project).name == "srgb"
    before = light_params(project)
    assert "camera_response" not in before                   # the default keeps the old keys
    project.settings.camera_response = "shoulder:16"
    assert camera_response(project).name == "shoulder:16"
    assert light_params(project)["camera_response"] == "shoulder:16"
    project.settings.camera_response = "missing.csv"
    with pytest.raises(InputError, match="camera response file not found"):
        camera_response(project)


def test_hdr_recovery_maps_unclipped_pixels_by_the_cameras_curve():
    from panocomp.lighting.itm import recover_hdr

    rng = np.random.default_rng(3)
    ldr = rng.integers(5, 200, (64, 128, 3), dtype=np.uint8)      # nothing clips
    curve = parse_response("shoulder:16")
    for method in ("gamma", "regions", "classical"):
        hdr = recover_hdr(ldr, method, response=curve)
        np.testing.assert_allclose(hdr, curve.decode_codes(ldr), rtol=0.01, atol=1e-6, err_msg=method)
    ldr[20:24, 40:44] = 255                                        # a clipped lamp: expanded above the clip
    hdr = recover_hdr(ldr, "regions", response=curve)
    assert hdr[21, 41].min() >= 1.0
    np.testing.assert_allclose(hdr[:10], curve.decode_codes(ldr[:10]), rtol=0.01, atol=1e-6)


def test_composite_mixes_light_in_the_cameras_curve():
    from panocomp.engine.render import composite_over, decode_footage

    curve = parse_response("shoulder:16")
    frame = np.random.default_rng(1).integers(0, 256, (16, 32, 3), dtype=np.uint8)
    half = np.zeros((16, 32, 4), np.float32)
    half[..., 3] = 0.5                       # half coverage of black: half the light of the frame
    out = composite_over(half, frame, response=curve)
    np.testing.assert_allclose(decode_footage(out, curve), 0.5 * decode_footage(frame, curve), rtol=0.08, atol=2e-4)
    shade = np.full((16, 32, 3), -0.5, np.float32)                # a shadow taking half the light
    out = composite_over(np.zeros((16, 32, 4), np.float32), frame, shade, response=curve)
    np.testing.assert_allclose(decode_footage(out, curve), 0.5 * decode_footage(frame, curve), rtol=0.08, atol=2e-4)
    assert not np.array_equal(out, composite_over(np.zeros((16, 32, 4), np.float32), frame, shade))


@gl
@pytest.mark.parametrize("spec", ["shoulder:16", "measured"])
def test_the_gpu_composite_encodes_with_the_cameras_curve(renderer, tmp_path, spec):
    from render_inputs import env_probe, mesh_asset, primitive, translation, uv_sphere

    from panocomp.engine.gltf import Material
    from panocomp.engine.render import DirectionalLight, FrameScene, ObjectDraw, ProbeSet, composite_over

    if spec == "measured":
        path = tmp_path / "r.csv"
        c = np.arange(256) / 255.0
        path.write_text("\n".join(f"{a} {b} {d}" for a, b, d in zip(c ** 2.0, c ** 2.3, c ** 2.6)))
        curve = read_response_file(path)
    else:
        curve = parse_response(spec)
    eye = np.array([0.0, 1.5, 0.0])
    ball = renderer.load_asset(mesh_asset([primitive(uv_sphere(0.3, 12, 24))],
                                          [Material(base_color_factor=np.array([0.8, 0.7, 0.6, 1.0]))]))
    env = np.full((32, 64, 3), 0.02, np.float32)
    env[:8] = 0.3
    sun = DirectionalLight(np.array([0.6, 0.7, 0.2]) / np.linalg.norm([0.6, 0.7, 0.2]), np.full(3, 0.2), specular=False)
    video = np.random.default_rng(0).integers(30, 220, (128, 256, 3), dtype=np.uint8)
    # the object alone (the encode table against the exact curve), then with its shadow on the plane
    # (where the layer pass and the composite pass may differ by a hair at the shadow's edge)
    for ground_y, tolerance in ((None, 1), (0.0, 3)):
        sc = FrameScene([ObjectDraw(ball, translation(0.3, 0.3, -1.8))], rotation=np.eye(3), centre=eye,
                        probes=ProbeSet([env_probe(env, eye)]), lights=[sun], ground_y=ground_y)
        renderer.set_camera_response(curve)
        try:
            layers = renderer.equirect_layers(sc, 256, 128)
            out = renderer.composite_equirect(sc, video)
        finally:
            renderer.set_camera_response(SRGB)
        change = np.zeros((128, 256, 3), np.float32) if layers.plane_change is None else layers.plane_change
        want = composite_over(layers.objects, video, change, response=curve)
        changed = (layers.objects[..., 3] > 0) | np.any(change != 0, axis=2)
        assert changed.sum() > 100
        diff = np.abs(out.astype(int) - want)
        assert diff.max() <= tolerance and np.mean(diff[changed] > 1) < 0.01
        assert np.array_equal(out[~changed], video[~changed])
        srgb = composite_over(layers.objects, video, change)
        assert np.abs(srgb.astype(int) - want)[changed].max() > 3          # the curve matters


def test_an_hlg_tagged_video_is_decoded_as_hlg(tmp_path):
    import av

    from panocomp.app.pipeline.stage_inputs import camera_response
    from panocomp.engine.project import create_project
    from panocomp.engine.video import probe_video

    path = tmp_path / "hlg.mp4"
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=10)
        stream.width, stream.height, stream.pix_fmt = 64, 32, "yuv420p"
        stream.codec_context.color_trc = 18                 # ARIB STD-B67, as phones' HLG footage
        for k in range(3):
            img = np.full((32, 64, 3), 40 * k + 60, np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    info = probe_video(path)
    assert info.transfer == "arib-std-b67"
    project = create_project(tmp_path / "proj", path, video_info=info.to_dict())
    assert camera_response(project).name == "hlg"
    project.settings.camera_response = "srgb"               # the user's word beats the tag
    assert camera_response(project).name == "srgb"


def test_panocomp_response_measures_a_bracketed_set(tmp_path):
    from test_cli import panocomp

    curve = parse_response("shoulder:4")
    times = [1 / 8, 1 / 4, 1 / 2, 1, 2, 4]
    paths = bracketed_photos(tmp_path, curve, times, exif=False)
    out = tmp_path / "camera.csv"
    r = panocomp("response", out, *paths, "--times", "1/8", "1/4", "0.5", "1", "2", "4")
    assert r.returncode == 0, r.stderr
    measured = parse_response("camera.csv", root=tmp_path)
    codes = np.array([32, 64, 128, 192, 240])
    np.testing.assert_allclose(measured.table[codes], curve.table[codes], rtol=0.05)
    jpgs = bracketed_photos(tmp_path, curve, times, exif=True)                    # the times from EXIF
    assert panocomp("response", tmp_path / "exif.csv", *jpgs).returncode == 0
    bad = panocomp("response", tmp_path / "x.csv", *paths)                 # PNGs carry no EXIF
    assert bad.returncode == 2 and "--times" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    same = panocomp("response", tmp_path / "x.csv", paths[0], paths[1], "--times", "1", "1")
    assert same.returncode == 2 and "bracket the exposure" in same.stderr
    assert not (tmp_path / "x.csv").exists()


def test_panocomp_itm_takes_the_cameras_curve(tmp_path):
    import cv2

    from test_cli import panocomp

    from panocomp.engine.io import read_hdr_image

    ldr = np.random.default_rng(2).integers(10, 200, (32, 64, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "in.png"), ldr[..., ::-1])
    for spec in ("srgb", "shoulder:16"):
        r = panocomp("itm", tmp_path / "in.png", tmp_path / f"{spec[:5]}.exr", "--method", "gamma",
                     "--camera-response", spec)
        assert r.returncode == 0, r.stderr
        np.testing.assert_allclose(read_hdr_image(tmp_path / f"{spec[:5]}.exr"),
                                   parse_response(spec).decode_codes(ldr), rtol=2e-3, atol=1e-6)
    r = panocomp("itm", tmp_path / "in.png", tmp_path / "x.exr", "--camera-response", "sepia")
    assert r.returncode == 2 and "not a curve" in r.stderr
