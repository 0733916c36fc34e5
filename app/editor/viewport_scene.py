"""What the viewport shows of the open document, Qt-free: the compositor of its shot (rebuilt when
the stage results change — in the editor from a ShotLoader's bundle, read off the UI thread, so
only the GL upload happens here; the objects handed to it when they change), the levelled world
of the light entry (the camera pose of each frame, the floor), the overlays' data, and the
composited image of a frame through a view — kept until something it depends on changes, so a
repaint for a hover or a gizmo costs no compositing.

Before the light stage has run there is no world: the plain video frame is shown in the footage's
own orientation and :attr:`ViewportScene.hint` says what to run.
"""
from __future__ import annotations

import math

import numpy as np

from panocomp.engine.errors import PanocompError
from panocomp.engine.geometry import perspective_grid_bearings, rotate_equirect, sample_equirect

from .overlays import OverlayData, load_overlay_data
from .view_camera import Projector

STALE_HINT = "The settings changed: showing the last processing results until Process runs again."
HINT_UNPROCESSED = ("Showing the video only. Run Process (Tasks panel) to track the camera, find the ground "
                    "and light the shot; then drop glTF models here.")


class ViewportScene:
    """The document's shot for the viewport; ``renderer``: the viewport's engine Renderer on Qt's
    GL context (None until GL is up: no compositor, the plain frame)."""

    def __init__(self):
        self.document = None
        self.renderer = None
        self.compositor = None
        self.world = None                 # scene_edit.SceneWorld (None before the light stage)
        self.overlay = OverlayData()
        self.hint = ""                    # what to tell the user (no results, a broken model …)
        self.broken: dict[str, str] = {}  # object id → why it is not drawn
        self.render_error = ""            # why the last image has no objects drawn ("" when it has)
        self.version = 0                  # bumps whenever the composited image may change
        self.background = False           # the results come read by a ShotLoader (:meth:`take`)
        self._bundle = None               # the ShotBundle the shot is built from (None: read it here)
        self._stale_results = True
        self._keep_stale = False
        self._stale_objects = True
        self._cache_key = None
        self._cache_image = None

    # -- invalidation (the widget calls these from the document's signals) -----------------------
    def set_document(self, doc) -> None:
        self.document = doc
        if self.background:                # nothing of the last document stays while the new one reads
            self._drop_compositor()
            self.world, self.overlay, self.hint, self._bundle = None, OverlayData(), "", None
            self.version += 1
            return
        self.results_changed()

    def take(self, bundle) -> None:
        """The loader read the document's results: the shot is built from them at the next paint
        (only the GL upload is left to do there)."""
        self._bundle = bundle
        self._stale_results = True
        if bundle.world is not None or self.world is not None or self.compositor is not None:
            self.version += 1                # else the plain frame stays as it is: no composite again

    def rebuild(self) -> None:
        """Build the shot again from what was read (GL just came up)."""
        self._stale_results = True
        self.version += 1

    def results_changed(self) -> None:
        if self.background:                # the loader reads them and calls take()
            return
        self._bundle = None
        self._stale_results = True
        self._keep_stale = False
        self.version += 1

    def settings_changed(self) -> None:
        """The settings changed (a light, the ground points …): the shot is rebuilt from the entry
        of the new settings if one exists, else the last one stays on screen until Process."""
        if self.background:
            return
        self._bundle = None
        self._stale_results = True
        self._keep_stale = True
        self.version += 1

    def objects_changed(self) -> None:
        self._stale_objects = True
        self.version += 1

    def release(self) -> None:
        self._drop_compositor()
        self._cache_image = None

    def _drop_compositor(self) -> None:
        comp, self.compositor = self.compositor, None
        if comp is not None and self.renderer is not None:
            # the compositor shares our renderer: its uploaded models go with it (by its cache)
            for _mtime, handle in getattr(comp, "_assets", {}).values():
                self.renderer.unload_asset(handle)

    # -- bringing it up to date -------------------------------------------------------------------
    def refresh(self) -> None:
        """Rebuild what went stale (called at paint time, with the GL context current)."""
        if self._stale_results:
            bundle = self._bundle
            if bundle is None and not self.background:
                from .shot_bundle import read_bundle

                doc = self.document
                bundle = read_bundle(None if doc is None else doc.project, () if doc is None else doc.objects,
                                     self._keep_stale)
            self._stale_results = False
            if bundle is not None:
                self._stale_objects = True
                self._rebuild(bundle)
        if self._stale_objects:
            self._stale_objects = False
            self._hand_objects()

    def _rebuild(self, bundle) -> None:
        from panocomp.app.pipeline.composite import Compositor

        if bundle.after_settings and bundle.entry is None and self.world is not None:
            self.hint = STALE_HINT           # the last shot stays until Process runs again
            return
        self._drop_compositor()
        self.world, self.overlay, self.hint = None, OverlayData(), ""
        doc = self.document
        if doc is None or bundle.project is not doc.project:
            return
        self.world, self.overlay = bundle.world, bundle.overlay
        if self.world is None:
            self.hint = bundle.error or HINT_UNPROCESSED
            return
        if self.world.floor_y is None:
            self.hint = "No ground plane was found: objects cannot be dropped onto the floor yet."
        if self.renderer is None:
            return
        if bundle.shot is None:
            self.hint = bundle.error or "Objects cannot be drawn: the shot could not be read."
            return
        try:
            self.compositor = Compositor(doc.project, self.renderer, shot=bundle.shot, models=bundle.models)
            self.compositor.set_objects([])
        except (PanocompError, OSError, ValueError) as exc:
            self.compositor = None
            self.hint = f"Objects cannot be drawn: {exc}"

    def _hand_objects(self) -> None:
        """The document's objects to the compositor; a model that cannot be read is left out (and said)."""
        comp, doc = self.compositor, self.document
        self.broken = {}
        if comp is None or doc is None:
            return
        objects = list(doc.objects)
        try:
            comp.set_objects(objects)
            return
        except (PanocompError, OSError, ValueError):
            pass
        good = []
        for obj in objects:
            try:
                comp.set_objects([obj])
                good.append(obj)
            except (PanocompError, OSError, ValueError) as exc:
                self.broken[obj.id] = str(exc)
        comp.set_objects(good)

    # -- the frame's pose ---------------------------------------------------------------------------
    def pose(self, frame: int):
        """(R_wc, centre) of the camera at ``frame`` in the levelled world, or None."""
        if self.world is None:
            return None
        traj = self.world.trajectory
        if not len(traj.timestamps):
            return None
        k = min(max(int(frame), 0), len(traj.timestamps) - 1)
        return traj.rotations[k], traj.centres[k]

    def projector(self, camera, width: int, height: int, frame: int) -> Projector:
        """The pixel ↔ world mapping of the view at ``frame`` (the camera frame at the origin when
        there is no world yet: bearings still work, world points mean nothing)."""
        pose = self.pose(frame)
        if pose is None:
            return Projector(camera, width, height, np.eye(3), np.zeros(3))
        r_wc, centre = pose
        return Projector(camera, width, height, np.eye(3) if camera.stabilised else r_wc, centre)

    def drawn_ids(self) -> list[str]:
        """Object ids in the compositor's draw order (a FrameScene's object index → id)."""
        return [] if self.compositor is None else [obj.id for obj, _ in self.compositor.objects]

    def frame_scene(self, frame: int, stabilised: bool):
        if self.compositor is None or not self.compositor.objects:
            return None
        try:
            return self.compositor.frame_scene(frame, stabilised)
        except (PanocompError, ValueError):
            return None

    # -- the image ------------------------------------------------------------------------------------
    def image(self, frame: int, video: np.ndarray, view) -> np.ndarray:
        """(H, W, 3) uint8 of ``view``: the objects composited over the video frame (the frame alone
        before the light stage has run), kept while nothing it depends on changes."""
        key = (frame, id(video), view, self.version, id(self.compositor))
        if key == self._cache_key and self._cache_image is not None:
            return self._cache_image
        img, self.render_error = None, ""
        if self.compositor is not None:         # the GPU resamples the frame, with or without objects
            try:
                img = self.compositor.composite(frame, video, view)
            except Exception as exc:   # noqa: BLE001 - a renderer failure shows the plain frame, never a crash
                self.render_error = f"Cannot draw the objects on frame {frame}: {exc}"
        if img is None:
            img = self.plain_image(frame, video, view)
        self._cache_key, self._cache_image = key, img
        return img

    def plain_image(self, frame: int, video: np.ndarray, view) -> np.ndarray:
        """The video frame alone through ``view`` (levelled when stabilised and the pose is known):
        resampled by the renderer when GL is up (a 0.5 Mpx view costs ≈ 0.4 s in numpy on a CPU
        here, a few ms in the GL pass), else by engine.geometry."""
        pose = self.pose(frame)
        to_camera = pose[0].T if (pose is not None and view.stabilised) else np.eye(3)
        if self.renderer is not None:
            try:
                return self._plain_gl(video, view, to_camera)
            except Exception:   # noqa: BLE001 - the numpy resample below still shows the frame
                pass
        if view.projection == "perspective":
            w, h = view.size
            bearings = perspective_grid_bearings(view.yaw, view.pitch, view.fov, w, h)
            return sample_equirect(video, bearings @ to_camera.T)
        size = tuple(view.size)
        if size == video.shape[1::-1] and np.array_equal(to_camera, np.eye(3)):
            return video
        return rotate_equirect(video, to_camera, out_size=size)

    def _plain_gl(self, video: np.ndarray, view, to_camera: np.ndarray) -> np.ndarray:
        from panocomp.engine.render import FrameScene

        nothing = FrameScene([], np.eye(3), np.zeros(3))
        if view.projection == "perspective":
            w, h = view.size
            return self.renderer.composite_perspective(nothing, video, view.yaw, view.pitch, view.fov, w, h, to_camera,
                                                       samples=view.samples)
        w, h = view.size if view.size is not None else video.shape[1::-1]
        if (w, h) == video.shape[1::-1] and np.array_equal(to_camera, np.eye(3)):
            return video
        return self.renderer.composite_equirect(nothing, video, w, h, to_camera, samples=view.samples)

    # -- objects under the cursor, and their size -----------------------------------------------------
    def bounds_sphere(self, object_id: str, time: float):
        """(world centre, radius) of an object's bounds at ``time``, or None when it is not drawn."""
        from panocomp.engine.scene import object_transform

        if self.compositor is None:
            return None
        for obj, handle in self.compositor.objects:
            if obj.id == object_id:
                lo, hi = (np.asarray(b, np.float64) for b in handle.asset.bounds())
                m = object_transform(obj, time)
                centre = (m @ np.append(0.5 * (lo + hi), 1.0))[:3]
                scale = float(np.max(np.linalg.norm(m[:3, :3], axis=0)))
                return centre, 0.5 * float(np.linalg.norm(hi - lo)) * scale
        return None

    def box_edges(self, object_id: str, time: float):
        """(a, b) world segments of an object's bounding box at ``time`` (the flat view's outline)."""
        from panocomp.engine.scene import object_transform

        if self.compositor is None:
            return None
        for obj, handle in self.compositor.objects:
            if obj.id == object_id:
                lo, hi = (np.asarray(b, np.float64) for b in handle.asset.bounds())
                corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
                m = object_transform(obj, time)
                c = corners @ m[:3, :3].T + m[:3, 3]
                pairs = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
                return c[[i for i, _ in pairs]], c[[j for _, j in pairs]]
        return None


def pixel_angle(projector) -> float:
    """The angle one viewport pixel spans at the view's centre (picking's ray width)."""
    if projector.flat:
        return 2.0 * math.pi / max(projector.rect[2], 1)
    return projector.camera.fov / max(projector.width, 1)


__all__ = ["ViewportScene", "HINT_UNPROCESSED", "STALE_HINT", "pixel_angle"]
