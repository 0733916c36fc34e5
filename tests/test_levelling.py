"""The levelling policy (lighting/levelling.py): which witness of up wins, and what the user is told."""
from pathlib import Path

import numpy as np
import pytest

import panocomp.lighting.levelling as L
from panocomp.engine.errors import InputError
from panocomp.engine.geometry import Trajectory, rotation_from_rotvec
from panocomp.engine.project import Settings


def room(rng, floor_points=200, tilt_deg=0.0):
    """Points of a 6 m room (floor y = 0) and 20 upright cameras at 1.5 m, the world tilted about x."""
    floor = np.c_[rng.uniform(-3, 3, floor_points), np.zeros(floor_points), rng.uniform(-3, 3, floor_points)]
    walls = np.c_[np.full(300, 3.0), rng.uniform(0, 3, 300), rng.uniform(-3, 3, 300)]
    pts = np.vstack([floor, walls]) + rng.normal(0, 0.003, (floor_points + 300, 3))
    cams = np.c_[np.linspace(-1, 1, 20), np.full(20, 1.5), np.zeros(20)]
    tilt = rotation_from_rotvec([np.radians(tilt_deg), 0.0, 0.0])
    rots = np.repeat(tilt[None], 20, axis=0)
    traj = Trajectory(np.arange(20) / 30.0, rots, cams @ tilt.T)
    return pts @ tilt.T, traj, tilt @ [0.0, 1.0, 0.0]


WHERE = Path("/p/project.json")


def settings(**values):
    return Settings(**values)


def angle(a, b):
    return np.degrees(np.arccos(np.clip(np.dot(a, b), -1, 1)))


def test_trusted_floor_levels_and_gives_the_height():
    pts, traj, true_up = room(np.random.default_rng(0), tilt_deg=0.0)
    tilted = traj.rotations @ rotation_from_rotvec([0.0, 0.0, np.radians(4.0)])   # the camera leans 4°
    traj = Trajectory(traj.timestamps, tilted, traj.centres)
    up, doc, warnings = L.level_and_ground(traj, pts, {"scale": "relative"}, settings(camera_height_m=1.5), where=WHERE)
    assert angle(up, true_up) < 0.2 and doc["up_source"] == "ground plane (auto)"
    assert doc["tilt_corrected_deg"] == pytest.approx(4.0, abs=0.2)
    assert doc["camera_height"] == pytest.approx(1.5, rel=0.01) and doc["metres_per_unit"] == pytest.approx(1.0, rel=0.01)
    assert doc["plane"]["trusted"] and warnings == []


def test_few_floor_points_do_not_tilt_the_horizon():
    """A plane on a handful of points (a nearly static camera) is not used for up: the camera's own
    up axis is, and the user is told why; with 10+ points it still measures the camera height."""
    pts, traj, true_up = room(np.random.default_rng(1), floor_points=12)
    pts = pts[np.r_[np.arange(12), 12 + np.flatnonzero(pts[12:, 1] > 0.5)]]   # no wall points near the floor
    pts = np.vstack([pts, [[2.9, 0.1, -2.0], [2.9, 0.05, 2.0], [-1.0, 0.6, 2.9]]])
    up, doc, warnings = L.level_and_ground(traj, pts, {"scale": "relative"}, settings(), where=WHERE)
    assert angle(up, true_up) < 1e-6 and doc["up_source"].startswith("camera up axis")
    assert not doc["plane"]["trusted"]
    assert any(f"at least {L.MIN_FLOOR_POINTS} are needed" in w for w in warnings)


def test_lines_overrule_a_plane_that_disagrees(monkeypatch):
    pts, traj, true_up = room(np.random.default_rng(2))
    lines_up = rotation_from_rotvec([0.0, 0.0, np.radians(3.0)]) @ true_up
    monkeypatch.setattr(L, "up_from_video_lines", lambda video, tr, guess: (lines_up, {"lines": 50, "inliers": 40}))
    up, doc, warnings = L.level_and_ground(traj, pts, {"scale": "relative"}, settings(), video="v.mp4")
    assert angle(up, lines_up) < 1e-9 and doc["up_source"] == "vertical lines (40 of 50)"
    assert any("tilted 3.0° from the video's vertical lines" in w for w in warnings)
    # the user can insist on the plane, or on the camera's own axis
    up, doc, _ = L.level_and_ground(traj, pts, {"scale": "relative"}, settings(level="ground"), video="v.mp4")
    assert angle(up, true_up) < 0.2 and doc["level"] == "ground"
    up, _, _ = L.level_and_ground(traj, pts, {"scale": "relative"}, settings(level="camera"), video="v.mp4")
    assert angle(up, true_up) < 1e-6
    # agreeing witnesses: the plane, and the source says both
    monkeypatch.setattr(L, "up_from_video_lines", lambda video, tr, guess: (true_up, {"lines": 50, "inliers": 40}))
    _, doc, warnings = L.level_and_ground(traj, pts, {"scale": "relative"}, settings(), video="v.mp4")
    assert doc["up_source"].startswith("ground plane (auto); vertical lines (40 of 50) within") and warnings == []


def test_forced_modes_without_their_witness_say_so():
    pts, traj, _ = room(np.random.default_rng(3))
    for level, cams in (("vertical_lines", {"scale": "relative"}), ("ground", {"scale": "none"})):
        with pytest.raises(InputError) as err:
            L.level_and_ground(traj, pts, cams, settings(level=level), where=WHERE)
        assert err.value.path == str(WHERE) and "settings.level" in err.value.message and level in err.value.message
        assert "\n" not in str(err.value)


def test_a_selection_off_the_floor_is_questioned():
    pts, traj, _ = room(np.random.default_rng(4))
    wall = list(range(200, 230))                       # points on the wall x = 3
    up, doc, warnings = L.level_and_ground(traj, pts, {"scale": "relative"}, settings(ground_selection=wall), where=WHERE)
    assert doc["up_source"] == "ground plane (selection)"
    assert warnings == ["the selected plane is tilted 90° from the cameras' up axis: are the "
                        "selected points on the floor?"]


def test_a_tumbling_camera_searches_near_frame_zero():
    rng = np.random.default_rng(5)
    rots = np.stack([rotation_from_rotvec(v) for v in rng.normal(0, 1.5, (30, 3))])
    rots[0] = np.eye(3)
    prior, note = L.camera_up_prior(rots)
    assert np.allclose(prior, [0, 1, 0]) and "up is searched near frame 0's orientation" in note
    upright = np.repeat(np.eye(3)[None], 5, axis=0)
    assert L.camera_up_prior(upright)[1] is None
