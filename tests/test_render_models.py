"""Every shared sample model renders: a non-empty, plausible image under a uniform probe and a sun
(the Fox in mid-stride through GPU skinning)."""
from pathlib import Path

import numpy as np
import pytest

from gl_skip import gl
from render_inputs import env_probe

SHARED = Path(__file__).resolve().parents[2] / "shared" / "assets" / "gltf"
MODELS = ["Box.glb", "BoxTextured.glb", "DamagedHelmet.glb", "Duck.glb", "Fox.glb", "suzi.glb"]


@gl
@pytest.mark.shared
@pytest.mark.parametrize("name", MODELS)
def test_shared_model_renders(renderer, name):
    from panocomp.engine.gltf import load_gltf
    from panocomp.engine.render import DirectionalLight, FrameScene, ObjectDraw, ObjectStyle, ProbeSet

    if not (SHARED / name).exists():
        pytest.skip(f"{SHARED} is absent")
    asset = load_gltf(SHARED / name)
    lo, hi = asset.bounds()
    size = float(np.max(hi - lo))
    centred = np.eye(4)
    centred[:3, 3] = -(lo + hi) / 2
    side_on = np.array([[0.0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]])   # 90° about y
    ahead = np.eye(4)
    ahead[2, 3] = -2.0
    model = ahead @ side_on @ np.diag([1.0 / size] * 3 + [1.0]) @ centred   # 1 unit across, 2 units ahead
    style = ObjectStyle(animation=0 if asset.animations else None)
    scene = FrameScene([ObjectDraw(renderer.load_asset(asset), model, style)], rotation=np.eye(3),
                       centre=np.zeros(3), probes=ProbeSet([env_probe(np.full((16, 32, 3), 0.5, np.float32))]),
                       lights=[DirectionalLight(np.array([0.3, 1.0, 0.5]), np.full(3, 2.0))], time=0.7)
    img = renderer.render_perspective(scene, 0.0, 0.0, np.deg2rad(50), 96, 96)
    alpha = img[..., 3]
    assert np.all(np.isfinite(img)) and img.min() >= 0.0
    assert 0.05 < np.mean(alpha > 0.5) < 0.9                      # the model fills part of the view
    rgb = img[alpha > 0.99, :3]
    assert 0.01 < float(np.median(rgb)) < 3.0 and np.ptp(rgb) > 0.01   # lit, shaded, not blown out
