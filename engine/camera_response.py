"""The camera response: how the footage's 8-bit codes relate to the light that reached the sensor.

Every stage that turns codes into light (the HDR recovery of the probes, the plane's albedo under
an object, an HDRI's exposure match) and the compositor that turns an object's light back into codes
use one :class:`CameraResponse`, so a white object lit by the probes encodes like a white wall of
the video whatever the camera's curve. The project's ``camera_response`` setting names it, as a
compositor's input colourspace does:

    srgb            IEC 61966-2-1 (the default: what 8-bit footage and stills usually are)
    rec709          the BT.709 camera OETF, inverted
    gamma:G         a pure power law, linear = code^G (gamma:1 is linear footage)
    hlg             BT.2100 hybrid log-gamma (``arib-std-b67``), inverted to scene light
    pq              SMPTE ST 2084, inverted to display light
    shoulder:W      sRGB over an extended-Reinhard highlight shoulder that reaches the clip at W
                    times the light a plain sRGB curve would clip at (cameras' "looks" roll off so)
    FILE.csv|.txt   a measured response: 256 rows of code → linear light, one column or one per
                    channel (``panocomp response`` measures one from a bracketed set of photos:
                    :func:`calibrate_from_brackets`)
    FILE.cube       a 1D LUT (``LUT_1D_SIZE``) from code to linear light
    auto            the video's transfer tag (HLG, PQ, linear), else sRGB

Linear light is scaled so that the clip level, code 255, is 1.0 (what the ITM expands above).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from panocomp.engine.colour import srgb_eotf, srgb_oetf
from panocomp.engine.errors import InputError

CODES = np.arange(256) / 255.0
TOP_BAND = (200, 240)           # a measured response's codes above this band are extrapolated from it
ENCODE_LUT_SIZE = 4096          # the GPU's encode table, sampled at u = linear^(1/4)
RESPONSE_FILES = (".csv", ".txt", ".cube")
NAMED = ("auto", "srgb", "rec709", "hlg", "pq")
_PARAM = re.compile(r"^(gamma|shoulder):([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)$")
# the video's transfer tags (FFmpeg's color_trc names) that say more than "display it as usual"
TRANSFER_TAGS = {"arib-std-b67": "hlg", "smpte2084": "pq", "linear": "gamma:1"}

_HLG_A = 0.17883277
_HLG_B = 1.0 - 4.0 * _HLG_A
_HLG_C = 0.5 - _HLG_A * np.log(4.0 * _HLG_A)
_PQ = dict(m1=2610 / 16384, m2=2523 / 4096 * 128, c1=3424 / 4096, c2=2413 / 4096 * 32, c3=2392 / 4096 * 32)


def _rec709_decode(e):
    return np.where(e < 0.081, e / 4.5, np.power((np.maximum(e, 0.081) + 0.099) / 1.099, 1 / 0.45))


def _rec709_encode(y):
    return np.where(y < 0.018, 4.5 * y, 1.099 * np.power(np.maximum(y, 0.018), 0.45) - 0.099)


def _hlg_decode(e):
    lo = e * e / 3.0
    hi = (np.exp((np.maximum(e, 0.5) - _HLG_C) / _HLG_A) + _HLG_B) / 12.0
    return np.where(e <= 0.5, lo, hi)


def _hlg_encode(y):
    lo = np.sqrt(3.0 * np.maximum(y, 0.0))
    hi = _HLG_A * np.log(np.maximum(12.0 * y - _HLG_B, 1e-12)) + _HLG_C
    return np.where(y <= 1.0 / 12.0, lo, hi)


def _pq_decode(e):
    p = np.power(np.clip(e, 0.0, 1.0), 1.0 / _PQ["m2"])
    return np.power(np.maximum(p - _PQ["c1"], 0.0) / (_PQ["c2"] - _PQ["c3"] * p), 1.0 / _PQ["m1"])


def _pq_encode(y):
    p = np.power(np.clip(y, 0.0, 1.0), _PQ["m1"])
    return np.power((_PQ["c1"] + _PQ["c2"] * p) / (1.0 + _PQ["c3"] * p), _PQ["m2"])


def _shoulder(white: float):
    w2 = 1.0 / (white * white)

    def decode(e):                   # y(1 + x) = x + x² w2  →  w2 x² + (1 − y) x − y = 0
        y = srgb_eotf(e)
        b = 1.0 - y
        return (-b + np.sqrt(b * b + 4.0 * w2 * y)) / (2.0 * w2) / white

    def encode(lin):
        x = np.maximum(lin, 0.0) * white
        return srgb_oetf(x * (1.0 + x * w2) / (1.0 + x))

    return decode, encode


@dataclass(frozen=True)
class CameraResponse:
    """A monotone curve between codes (0–1) and linear light (clip = 1), per channel.

    ``decode``/``encode`` take and give float64 arrays of any shape whose last axis is RGB; the
    closed-form curves are exact both ways, a measured table is interpolated linearly between codes.
    """

    name: str
    table: np.ndarray = field(repr=False)                 # (256, 3) float64: code k → linear light
    _decode: object = field(default=None, repr=False, compare=False)
    _encode: object = field(default=None, repr=False, compare=False)

    @property
    def is_srgb(self) -> bool:
        return self.name == "srgb"

    def decode(self, e: np.ndarray) -> np.ndarray:
        """Encoded values in [0, 1] → linear light."""
        e = np.clip(np.asarray(e, np.float64), 0.0, 1.0)
        if self._decode is not None:
            return self._decode(e)
        return _per_channel(e, CODES, self.table)

    def encode(self, linear: np.ndarray) -> np.ndarray:
        """Linear light → encoded values in [0, 1] (light above the clip encodes as 1)."""
        y = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
        if self._encode is not None:
            return np.clip(self._encode(y), 0.0, 1.0)
        return _per_channel(y, self.table, CODES)

    @property
    def grey(self) -> bool:
        """One curve for all three channels (then values need no RGB axis)."""
        return bool(np.all(self.table == self.table[:, :1]))

    def decode_codes(self, codes: np.ndarray) -> np.ndarray:
        """uint8 codes (…, 3), or of any shape when the curve is :attr:`grey` → float32 linear light."""
        c = np.asarray(codes, np.uint8)
        lut = self.table.astype(np.float32)
        if c.shape[-1:] != (3,):
            if not self.grey:
                raise ValueError(f"a per-channel response needs RGB codes (…, 3), got {c.shape}")
            return lut[c, 0]
        return np.stack([lut[c[..., i], i] for i in range(3)], axis=-1)

    def encode_codes(self, linear: np.ndarray) -> np.ndarray:
        """float linear light (…, 3) → uint8 codes, rounded."""
        return np.clip(np.round(255.0 * self.encode(linear)), 0, 255).astype(np.uint8)

    def encode_lut(self, size: int = ENCODE_LUT_SIZE) -> np.ndarray:
        """(size, 3) float32 encoded values at linear light u⁴, u = 0 … 1 (the GPU's table; a fourth
        root spends its texels where codes are dense in light, the shadows)."""
        u = np.linspace(0.0, 1.0, size)
        return self.encode(np.repeat((u ** 4)[:, None], 3, axis=1)).astype(np.float32)


def _per_channel(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """np.interp per RGB channel (``x``'s last axis is RGB, or any shape for a grey curve; xp, fp
    are (256,) or (256, 3))."""
    if x.shape[-1:] != (3,):
        grey = (xp if xp.ndim == 2 else fp)
        if not np.all(grey == grey[:, :1]):
            raise ValueError(f"a per-channel response needs RGB values (…, 3), got {x.shape}")
        return np.interp(x, xp if xp.ndim == 1 else xp[:, 0], fp if fp.ndim == 1 else fp[:, 0])
    xp = np.broadcast_to(xp[:, None] if xp.ndim == 1 else xp, (len(xp), 3))
    fp = np.broadcast_to(fp[:, None] if fp.ndim == 1 else fp, (len(fp), 3))
    return np.stack([np.interp(x[..., c], xp[:, c], fp[:, c]) for c in range(3)], axis=-1)


def _closed_form(name: str, decode, encode) -> CameraResponse:
    scale = float(decode(np.array(1.0)))
    table = np.repeat((decode(CODES) / scale)[:, None], 3, axis=1)
    return CameraResponse(name, table, lambda e: decode(e) / scale, lambda y: encode(y * scale))


SRGB = _closed_form("srgb", srgb_eotf, srgb_oetf)


def auto_curve(transfer: str | None) -> str:
    """The curve ``auto`` means for a video's transfer tag (FFmpeg's color_trc name)."""
    return TRANSFER_TAGS.get(str(transfer or "").lower(), "srgb")


def parse_response(spec: str | None, root: Path | None = None, transfer: str | None = None) -> CameraResponse:
    """The response a ``camera_response`` setting names (see the module's list); ``root`` is the
    project folder a file is relative to, ``transfer`` the video's color_trc tag (for ``auto``)."""
    spec = "auto" if spec is None else str(spec).strip()
    low = spec.lower()
    if low == "auto":
        low = auto_curve(transfer)
    if low == "srgb":
        return SRGB
    if low == "rec709":
        return _closed_form("rec709", _rec709_decode, _rec709_encode)
    if low == "hlg":
        return _closed_form("hlg", _hlg_decode, _hlg_encode)
    if low == "pq":
        return _closed_form("pq", _pq_decode, _pq_encode)
    m = _PARAM.match(low)
    if m:
        kind, value = m.group(1), float(m.group(2))
        if kind == "gamma":
            if not 0.2 <= value <= 5.0:
                raise InputError(f"camera_response gamma:{m.group(2)}: the exponent must be within 0.2–5")
            return _closed_form(f"gamma:{value:g}", lambda e: np.power(e, value), lambda y: np.power(y, 1.0 / value))
        if not 1.0 < value <= 1000.0:
            raise InputError(f"camera_response shoulder:{m.group(2)}: the white point must be within 1–1000 "
                             "(how many times brighter than sRGB's clip the camera clips)")
        return _closed_form(f"shoulder:{value:g}", *_shoulder(value))
    if Path(spec).suffix.lower() in RESPONSE_FILES:
        path = Path(spec) if root is None or Path(spec).is_absolute() else Path(root) / spec
        return read_response_file(path)
    raise InputError(f"camera_response {spec!r}: not a curve panocomp knows; give one of "
                     f"{', '.join(NAMED)}, gamma:G, shoulder:W, or a .csv/.txt/.cube response file")


def read_response_file(path: Path) -> CameraResponse:
    """A measured response from a file, resampled to the 256 codes and checked: finite, rising."""
    path = Path(path)
    try:
        text = path.read_text("utf-8", errors="strict")
    except FileNotFoundError:
        raise InputError("camera response file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the camera response file: {exc}", path) from None
    if len(text) > 4_000_000:
        raise InputError("the camera response file is over 4 MB: not a 1D response", path)
    rows = _cube_rows(text, path) if path.suffix.lower() == ".cube" else _csv_rows(text, path)
    if rows.shape[0] < 2:
        raise InputError("the camera response file holds fewer than 2 rows", path)
    if not np.all(np.isfinite(rows)) or np.any(rows < 0):
        raise InputError("the camera response holds a negative, NaN or infinite value", path)
    if rows.shape[1] == 1:
        rows = np.repeat(rows, 3, axis=1)
    at = np.linspace(0.0, 1.0, rows.shape[0])
    table = np.stack([np.interp(CODES, at, rows[:, c]) for c in range(3)], axis=1)
    if np.any(np.diff(table, axis=0) < -1e-9 * np.abs(table).max()):
        raise InputError("the camera response falls somewhere: a response rises with the code", path)
    if np.any(table[-1] <= table[0]):
        raise InputError("the camera response is flat: code 255 gives no more light than code 0", path)
    table = table / table[-1]
    table = table + np.arange(256)[:, None] * 1e-9          # strictly rising, so it inverts
    return CameraResponse(path.name, table / table[-1])


def _csv_rows(text: str, path: Path) -> np.ndarray:
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            vals = [float(v) for v in re.split(r"[,;\s]+", line) if v]
        except ValueError:
            raise InputError(f"line {n}: not numbers: {line[:60]!r}", path) from None
        if len(vals) not in (1, 3) or (rows and len(vals) != len(rows[0])):
            raise InputError(f"line {n}: expected 1 or 3 values (linear light of one code), "
                             f"got {len(vals)}", path)
        rows.append(vals)
    if len(rows) != 256:
        raise InputError(f"expected 256 rows (one per code 0–255), found {len(rows)}", path)
    return np.asarray(rows, np.float64)


def _cube_rows(text: str, path: Path) -> np.ndarray:
    size, rows = None, []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line or line.upper().startswith(("TITLE", "DOMAIN_MIN", "DOMAIN_MAX")):
            continue
        if line.upper().startswith("LUT_3D_SIZE"):
            raise InputError("a 3D LUT maps colours, not a camera's response: give a 1D LUT", path)
        if line.upper().startswith("LUT_1D_SIZE"):
            try:
                size = int(line.split()[1])
            except (IndexError, ValueError):
                raise InputError(f"line {n}: LUT_1D_SIZE needs a whole number", path) from None
            if not 2 <= size <= 65536:
                raise InputError(f"LUT_1D_SIZE {size} is outside 2–65536", path)
            continue
        try:
            vals = [float(v) for v in line.split()]
        except ValueError:
            raise InputError(f"line {n}: not a .cube keyword or three numbers: {line[:60]!r}", path) from None
        if len(vals) != 3:
            raise InputError(f"line {n}: expected three numbers, got {len(vals)}", path)
        rows.append(vals)
    if size is None:
        raise InputError("no LUT_1D_SIZE line: not a 1D .cube LUT", path)
    if len(rows) != size:
        raise InputError(f"LUT_1D_SIZE says {size} rows, the file holds {len(rows)}", path)
    return np.asarray(rows, np.float64)


def calibrate_from_brackets(images: list[np.ndarray], times: list[float], names: list | None = None) -> CameraResponse:
    """The camera's response measured from a bracketed set: the same view (tripod, same aperture
    and ISO) shot at several exposure times, 8-bit RGB (Debevec & Malik 1997, OpenCV's
    ``CalibrateDebevec``). Clear errors for sets it cannot measure from."""
    import cv2

    names = [str(n) for n in (names or [f"image {k + 1}" for k in range(len(images))])]
    if len(images) < 2:
        raise InputError("a bracketed set needs at least two images of the same view at different exposures")
    if len(times) != len(images):
        raise InputError(f"{len(images)} images but {len(times)} exposure times")
    t = np.asarray(times, np.float64)
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise InputError("exposure times must be positive seconds (e.g. 1/60 = 0.0167)")
    if len(np.unique(np.round(np.log2(t), 2))) < 2:
        raise InputError("every image has the same exposure time: bracket the exposure (±1 EV or more)")
    shape = np.asarray(images[0]).shape
    for img, name in zip(images, names):
        a = np.asarray(img)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise InputError(f"{name}: expected an 8-bit RGB image, got {a.dtype} {a.shape}")
        if a.shape != shape:
            raise InputError(f"{name}: {a.shape[1]}×{a.shape[0]} differs from the first image's "
                             f"{shape[1]}×{shape[0]}: the set must be one view")
    bgr = [np.ascontiguousarray(np.asarray(img)[..., ::-1]) for img in images]
    rows = cv2.createCalibrateDebevec(samples=200).process(bgr, t.astype(np.float32)).reshape(256, 3)[:, ::-1]
    rows = np.maximum.accumulate(np.maximum(np.asarray(rows, np.float64), 0.0), axis=0)
    rows = rows - rows[0]
    # the top codes are where clipped highlights (and a JPEG's ringing around them) land whatever
    # the exposure: their light is unmeasured. They continue the well-exposed band's log slope.
    band = np.arange(TOP_BAND[0], TOP_BAND[1] + 1)
    with np.errstate(divide="ignore"):
        logs = np.log(np.maximum(rows[band], 1e-30))
    slope = np.polyfit(band, logs, 1)[0]
    top = np.arange(TOP_BAND[1] + 1, 256)
    rows[top] = rows[TOP_BAND[1]] * np.exp(np.outer(top - TOP_BAND[1], slope))
    if not np.all(np.isfinite(rows)) or np.any(rows[-1] <= 0):
        raise InputError("the set did not give a rising response: check that the images show one still view")
    table = rows / rows[-1] + np.arange(256)[:, None] * 1e-9
    return CameraResponse("measured", table / table[-1])


def write_response_file(path, response: CameraResponse) -> None:
    """The response as 256 rows ``r,g,b`` of linear light (code 0 … 255), written atomically."""
    from panocomp.engine.atomic import atomic_write_text

    lines = ["# camera response: linear light of codes 0-255 (R, G, B), clip = 1 (panocomp)"]
    lines += [",".join(f"{v:.9g}" for v in row) for row in response.table]
    atomic_write_text(Path(path), "\n".join(lines) + "\n")


__all__ = ["CameraResponse", "SRGB", "auto_curve", "parse_response", "read_response_file", "calibrate_from_brackets",
           "write_response_file", "RESPONSE_FILES", "TRANSFER_TAGS"]
