"""The schema of ``project.json``, declared: its settings, export block, scene objects and keyframes.

Users hand-edit these files, so an invalid one is reported as one line that names the field
(``objects[2].keyframes[0].rotation: expected 4 numbers, got 3``: engine.schema.validated).
Every model keeps the keys it does not know (``model_extra``) and writes them back, so a file
touched by a newer panocomp of the same schema loses nothing. Free-form values (``video_info``, user lights, unknown
keys) must be plain JSON with finite numbers; their objects are written with sorted keys, so the
file's bytes depend only on its content.

Where the file lives and how it is read and written: :mod:`.storage`.
"""
from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated, Any, Literal, get_args

from pydantic import (AfterValidator, AllowInfNan, BaseModel, BeforeValidator, ConfigDict, Field,
                      PlainSerializer, Strict, model_serializer, model_validator)

from ..schema import FieldError, describe
from ..geometry.rotations import quat_canonical

SCHEMA_VERSION = 1
ASSET_SUFFIXES = (".glb", ".gltf")
HDRI_SUFFIXES = (".exr", ".hdr")
MAX_LIGHTS = 8
ItmMethod = Literal["auto", "regions", "blend", "learned", "classical", "gamma"]
"""HDR recovery of the probe frames (lighting.itm): auto = the benchmark's winner."""
LevelMode = Literal["auto", "ground", "vertical_lines", "camera"]
"""Where the horizon comes from (lighting/levelling.py)."""
ITM_METHODS: tuple[str, ...] = get_args(ItmMethod)
LEVEL_MODES: tuple[str, ...] = get_args(LevelMode)


# --------------------------------------------------------------------------------------------
# value types


def _integral(v: Any) -> Any:
    """2048.0 in a hand-edited file is the whole number 2048 (1.5 and true are none)."""
    return int(v) if isinstance(v, float) and v.is_integer() else v


def _nonempty(s: str) -> str:
    if not s.strip():
        raise ValueError("must not be empty")
    return s


def _hdr_file(s: str) -> str:
    if not s.lower().endswith(HDRI_SUFFIXES):
        raise ValueError(f"expected an HDR panorama ({' or '.join(HDRI_SUFFIXES)}), got {s!r}")
    return s


def _camera_response(s: str) -> str:
    from pathlib import Path

    from panocomp.engine.camera_response import RESPONSE_FILES, parse_response
    from panocomp.engine.errors import InputError

    if Path(s).suffix.lower() in RESPONSE_FILES:
        return s                       # a file: read (and checked) by the stages that use it
    try:
        parse_response(s)
    except InputError as exc:
        raise ValueError(exc.message) from None
    return s.strip().lower()


def _nonzero(x: float) -> float:
    if x == 0.0:
        raise ValueError("a scale of 0 makes the object vanish; use visible: false")
    return x


def _canonical_quaternion(q: list[float]) -> list[float]:
    """Unit, w ≥ 0 (engine.geometry's rule), and unchanged bit for bit if it already is, which
    makes save → load → save a fixed point."""
    try:
        c = [float(x) for x in quat_canonical(q)]
    except ValueError:
        raise ValueError("the zero quaternion is not a rotation "
                         "(x, y, z, w; [0, 0, 0, 1] is no rotation)") from None
    sign = 1.0 if sum(a * b for a, b in zip(q, c)) >= 0 else -1.0
    flipped = [sign * float(x) for x in q]
    return flipped if max(abs(a - b) for a, b in zip(flipped, c)) <= 1e-12 else c


def _timestamp(s: str) -> str:
    if s:
        try:
            datetime.fromisoformat(s)
        except ValueError:
            raise ValueError(f"not an ISO 8601 timestamp: {s!r}") from None
    return s


def _asset(s: str) -> str:
    if not s.lower().endswith(ASSET_SUFFIXES):
        raise ValueError(f"expected a .glb or .gltf file, got {s!r}")
    return s


def _plain_json(v: Any, loc: tuple[str | int, ...] = ()) -> Any:
    """A free-form value as JSON can hold it: finite numbers, string keys."""
    if isinstance(v, float) and not math.isfinite(v):
        raise FieldError(loc, f"must be finite, got {describe(v)}")
    if isinstance(v, dict):
        for k, x in v.items():
            if not isinstance(k, str):
                raise FieldError(loc, f"object keys must be strings, got {describe(k)}")
            _plain_json(x, loc + (k,))
    elif isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            _plain_json(x, loc + (i,))
    elif not (v is None or isinstance(v, (bool, int, float, str))):
        raise FieldError(loc, f"not a JSON value ({type(v).__name__})")
    return v


def _sorted(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _sorted(v[k]) for k in sorted(v)}
    if isinstance(v, (list, tuple)):
        return [_sorted(x) for x in v]
    return v


def _fixed(item: Any, n: int) -> Any:
    return Annotated[list[item], Field(min_length=n, max_length=n)]


Number = Annotated[float, Strict(), AllowInfNan(False)]
WholeNumber = Annotated[int, Strict(), BeforeValidator(_integral)]
Text = Annotated[str, Strict()]
Name = Annotated[str, Strict(), AfterValidator(_nonempty)]
Flag = Annotated[bool, Strict()]
Vec3 = _fixed(Number, 3)
Scale3 = _fixed(Annotated[Number, AfterValidator(_nonzero)], 3)
Quaternion = Annotated[_fixed(Number, 4), AfterValidator(_canonical_quaternion)]  # x, y, z, w
Colour = _fixed(Annotated[Number, Field(ge=0)], 3)  # linear RGB
Fraction = Annotated[Number, Field(ge=0, le=1)]
CapAngle = Annotated[Number, Field(ge=0, lt=90)]  # degrees from the nadir
Timestamp = Annotated[str, Strict(), AfterValidator(_timestamp)]
JsonObject = Annotated[dict[str, Any], AfterValidator(_plain_json), PlainSerializer(_sorted)]


class Document(BaseModel):
    """A part of project.json. Keys it does not know are kept (``model_extra``), checked as
    plain JSON, and written back after the known ones, sorted."""

    model_config = ConfigDict(extra="allow")

    @model_validator(mode="after")
    def _unknown_keys_are_plain_json(self):
        for k, v in self.__pydantic_extra__.items():
            _plain_json(v, (k,))
        return self

    @model_serializer(mode="wrap")
    def _unknown_keys_last_and_sorted(self, handler) -> dict[str, Any]:
        out = handler(self)
        unknown = self.__pydantic_extra__ or {}
        return {**{k: v for k, v in out.items() if k not in unknown},
                **{k: _sorted(out[k]) for k in sorted(unknown)}}


# --------------------------------------------------------------------------------------------
# the scene


class Keyframe(Document):
    """An object's transform at a video time. A channel left out (null) is not keyed here: it
    comes from the neighbouring keyframes that key it, else from the object itself."""

    time: Annotated[Number, Field(ge=0)]  # seconds into the video
    position: Vec3 | None = None          # levelled world, its units (metres once it has a scale)
    rotation: Quaternion | None = None    # x, y, z, w
    scale: Scale3 | None = None


def _increasing_times(keyframes: list[Keyframe]) -> list[Keyframe]:
    for i in range(1, len(keyframes)):
        before, t = keyframes[i - 1].time, keyframes[i].time
        if t <= before:
            raise FieldError((i, "time"), f"{t!r} s is not after keyframes[{i - 1}].time "
                                           f"{before!r} s (keyframes must be in increasing time order)")
    return keyframes


class Material(Document):
    """Overrides of the asset's own glTF material; null keeps the asset's value."""

    tint: Colour | None = None            # multiplies the base colour
    roughness: Fraction | None = None
    metallic: Fraction | None = None


class Animation(Document):
    """Which of the asset's glTF animations plays, and how fast (1 = as authored)."""

    clip: Name | None = None              # the animation's name in the asset; null: rest pose
    speed: Annotated[Number, Field(gt=0)] = 1.0


class SceneObject(Document):
    """A glTF asset placed in the levelled world of the light stage (y up; metres once the project
    has a scale, else the SfM units), optionally animated."""

    id: Name                              # unique in the project: what the scene refers to
    name: Text = ""                       # shown in the editor; unique when given
    asset: Annotated[Name, AfterValidator(_asset)]  # relative to the project where possible
    position: Vec3 = [0.0, 0.0, 0.0]
    rotation: Quaternion = [0.0, 0.0, 0.0, 1.0]  # x, y, z, w
    scale: Scale3 = [1.0, 1.0, 1.0]
    visible: Flag = True
    cast_shadows: Flag = True
    material: Material = Field(default_factory=Material)
    animation: Animation = Field(default_factory=Animation)
    keyframes: Annotated[list[Keyframe], AfterValidator(_increasing_times)] = []


# --------------------------------------------------------------------------------------------
# settings


class PerspectiveView(Document):
    """The virtual camera of a perspective export, in the levelled world, in degrees."""

    fov_deg: Annotated[Number, Field(gt=0, lt=180)] = 90.0      # horizontal
    yaw_deg: Annotated[Number, Field(ge=-180, le=180)] = 0.0    # longitude: 0 forward, 90 right
    pitch_deg: Annotated[Number, Field(ge=-90, le=90)] = 0.0    # latitude: up is positive


EvenSize = Annotated[WholeNumber, Field(ge=16, multiple_of=2)]  # H.264 yuv420p needs even sizes


class ExportSettings(Document):
    """The composited video. null: from the source video (its size, its frames, its rate)."""

    projection: Literal["equirect", "perspective"] = "equirect"
    width: EvenSize | None = None         # pixels
    height: EvenSize | None = None        # null: width / 2 (equirect), width · 9 / 16 (perspective)
    in_frame: Annotated[WholeNumber, Field(ge=0)] = 0
    out_frame: Annotated[WholeNumber, Field(ge=0)] | None = None  # the last frame written
    fps: Annotated[Number, Field(gt=0)] | None = None
    crf: Annotated[WholeNumber, Field(ge=0, le=51)] = 18  # H.264 quality, lower is better
    perspective: PerspectiveView = Field(default_factory=PerspectiveView)

    @model_validator(mode="after")
    def _frames_in_order(self):
        if self.out_frame is not None and self.out_frame < self.in_frame:
            raise FieldError(("out_frame",), f"{self.out_frame} is before in_frame {self.in_frame}")
        return self


class _UserLight(Document):
    """What project.json requires of a user light; the rest (position, intensity, kind …) is
    read by lighting.light.Light.from_dict, so the entry itself stays a plain dict."""

    direction: Vec3                       # towards the light


def _user_light(light: dict[str, Any]) -> dict[str, Any]:
    _UserLight.model_validate(light)
    return light


class Settings(Document):
    """Per-project choices; None means "let the stage decide" (from the video, by default).
    A null in the file is the default too (``panocomp settings KEY=null`` restores one)."""

    working_width: Annotated[WholeNumber, Field(ge=1)] | None = None  # equirect width stages use
    # the tracks refined at the video's own size (sfm.full_resolution): finer camera path, slower
    full_resolution: bool = False
    camera_height_m: Annotated[Number, Field(gt=0)] | None = None  # fixes the metric scale
    probe_segments: Annotated[WholeNumber, Field(ge=1)] | None = None  # along the trajectory
    mask: Name | None = None              # mask image (white = usable), camera frame, as stored
    track_nadir_mask_deg: CapAngle = 0.0  # tracking ignores features this close to the nadir
    nadir_mask_deg: CapAngle | None = None  # probes: the operator/tripod cap that is filled (20°)
    ground_selection: list[Annotated[WholeNumber, Field(ge=0)]] | None = None  # points.ply indices
    lights: list[Annotated[dict[str, Any], AfterValidator(_user_light),
                           PlainSerializer(_sorted)]] | None = None  # user lights: none estimated
    max_lights: Annotated[WholeNumber, Field(ge=1, le=MAX_LIGHTS)] = 1  # dominant lights estimated
    probe_width: Annotated[WholeNumber, Field(ge=64)] | None = None  # probe equirect width (1024)
    itm_method: ItmMethod = "auto"
    hdri: Annotated[Name, AfterValidator(_hdr_file)] | None = None  # the place's HDR panorama: probe light
    # how the footage's codes map to light (engine.camera_response: srgb, rec709, gamma:G, hlg, pq,
    # shoulder:W, a .csv/.cube file; auto = the video's transfer tag, else srgb)
    camera_response: Annotated[Name, AfterValidator(_camera_response)] = "auto"
    level: LevelMode = "auto"
    export: ExportSettings = Field(default_factory=ExportSettings)

    @model_validator(mode="before")
    @classmethod
    def _null_is_the_default(cls, data: Any) -> Any:
        if isinstance(data, dict):
            return {k: v for k, v in data.items() if v is not None or k not in cls.model_fields}
        return data


# --------------------------------------------------------------------------------------------
# the document


class ProjectDocument(Document):
    """What project.json holds (less ``schema_version``, which :mod:`.storage` reads first)."""

    video: Name                           # relative to the project folder where possible
    video_info: JsonObject = {}           # engine.video.probe_video's result, cached
    settings: Settings = Field(default_factory=Settings)
    objects: list[SceneObject] = []
    created: Timestamp = ""               # ISO 8601, UTC
    modified: Timestamp = ""              # ISO 8601, UTC; set when saved

    @model_validator(mode="after")
    def _ids_and_names_unique(self):
        for attr in ("id", "name"):
            seen: dict[str, int] = {}
            for i, o in enumerate(self.objects):
                value = getattr(o, attr)
                if value and value in seen:
                    raise FieldError(("objects", i, attr), f"duplicate {attr} {value!r} "
                                                            f"(objects[{seen[value]}] has it too)")
                seen.setdefault(value, i)
        return self
