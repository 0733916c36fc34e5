"""360° metadata in MP4/MOV files: Spherical Video V1 (XML in a ``uuid`` box) and V2 (``st3d``/``sv3d``).

Why our own box code: ffmpeg (and so PyAV) can neither write nor report this metadata reliably, yet
YouTube, VLC, Facebook and Google's spatial-media tool only treat a file as 360° when it is there.
The layouts follow google/spatial-media's RFCs:

* V1: ``trak/uuid`` with UUID ``ffcc8263-f855-4a93-8814-587a02521fdd`` + RDF/XML (``GSpherical:`` tags).
* V2: in the video sample entry (``stsd/avc1``): ``st3d`` = FullBox + uint8 stereo_mode (0 mono,
  1 top-bottom, 2 left-right); ``sv3d`` = Box{ ``svhd`` FullBox + NUL-terminated source string,
  ``proj`` Box{ ``prhd`` FullBox + int32 yaw, pitch, roll (16.16 degrees), ``equi`` FullBox +
  uint32 bounds top, bottom, left, right (0.32 fractions) } }.

Only the ``moov`` box is parsed into a tree and rewritten (it is small); ``mdat`` is copied as bytes.
Every enclosing size is recomputed on serialisation, 64-bit sizes are kept, and ``stco``/``co64``
chunk offsets pointing behind ``moov`` are shifted by the bytes inserted (``stco`` is widened to
``co64`` if a shifted offset no longer fits 32 bits); so are the absolute offsets of fragmented
files (``tfhd`` base-data-offset, ``tfra``).
"""
from __future__ import annotations

import os
import re
import shutil
import struct
import uuid as _uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator

from ..atomic import atomic_path
from ..errors import InputError, UsageError

SPHERICAL_UUID = _uuid.UUID("ffcc8263-f855-4a93-8814-587a02521fdd").bytes
STEREO_MODES = {"mono": 0, "top-bottom": 1, "left-right": 2}
_STEREO_NAMES = {v: k for k, v in STEREO_MODES.items()}
METADATA_SOURCE = "panocomp"

# Boxes that hold only child boxes (the path to the sample entries and the V2 boxes inside them).
_CONTAINERS = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"mvex",
               b"sv3d", b"proj", b"moof", b"traf", b"mfra"}
_VISUAL_ENTRY_PREFIX = 78  # reserved(6) dref(2) predef/reserved(16) w h(4) res(8) rsv(4) fc(2) name(32) depth(2) predef(2)
_STSD_PREFIX = 8           # version/flags(4) + entry_count(4)


@dataclass
class Box:
    """One ISO-BMFF box: either raw ``payload`` or ``prefix`` + ``children`` + ``trailing`` bytes."""

    type: bytes
    payload: bytes = b""
    children: list["Box"] | None = None
    prefix: bytes = b""
    trailing: bytes = b""
    large: bool = False  # keep a 64-bit size header if the file had one

    def body(self) -> bytes:
        if self.children is None:
            return self.payload
        return self.prefix + b"".join(c.to_bytes() for c in self.children) + self.trailing

    def to_bytes(self) -> bytes:
        body = self.body()
        size = 8 + len(body)
        if self.large or size > 0xFFFFFFFF:
            return struct.pack(">I4sQ", 1, self.type, size + 8) + body
        return struct.pack(">I4s", size, self.type) + body

    def find(self, *types: bytes) -> list["Box"]:
        return [c for c in (self.children or []) if c.type in types]

    def first(self, box_type: bytes) -> "Box | None":
        found = self.find(box_type)
        return found[0] if found else None


@dataclass
class _TopBox:
    type: bytes
    offset: int
    header: int
    size: int  # total, header included


@dataclass
class _Moov:
    top: list[_TopBox]
    moov: _TopBox
    tree: Box = field(repr=False)


# ---------------------------------------------------------------- parsing


def _iter_top_level(fh: BinaryIO, file_size: int) -> Iterator[_TopBox]:
    """Top-level box headers only (mdat is skipped by seeking, never read)."""
    pos = 0
    while pos + 8 <= file_size:
        fh.seek(pos)
        head = fh.read(8)
        size, box_type = struct.unpack(">I4s", head)
        header = 8
        if size == 1:
            ext = fh.read(8)
            if len(ext) < 8:
                return
            size = struct.unpack(">Q", ext)[0]
            header = 16
        elif size == 0:
            size = file_size - pos
        if size < header:
            raise ValueError(f"box {box_type!r} at byte {pos} has an invalid size {size}")
        yield _TopBox(box_type, pos, header, size)
        pos += size


def _parse_children(data: bytes, visual_entries: bool = False) -> tuple[list[Box], bytes]:
    """Parse ``data`` as a run of boxes; bytes that do not form a box are returned as trailing."""
    children: list[Box] = []
    pos = 0
    while pos + 8 <= len(data):
        size, box_type = struct.unpack_from(">I4s", data, pos)
        header = 8
        large = False
        if size == 1:
            if pos + 16 > len(data):
                break
            size = struct.unpack_from(">Q", data, pos + 8)[0]
            header, large = 16, True
        elif size == 0:
            size = len(data) - pos
        if size < header or pos + size > len(data) or not _plausible_type(box_type):
            break
        body = data[pos + header:pos + size]
        children.append(_parse_box(box_type, body, large, visual_entries))
        pos += size
    return children, data[pos:]


def _plausible_type(box_type: bytes) -> bool:
    return all(32 <= b < 127 or b == 0xA9 for b in box_type)


def _parse_box(box_type: bytes, body: bytes, large: bool, visual_entries: bool = False) -> Box:
    if box_type in _CONTAINERS:
        if box_type == b"trak":
            visual_entries = _trak_handler(body) == b"vide"
        kids, trailing = _parse_children(body, visual_entries)
        return Box(box_type, children=kids, trailing=trailing, large=large)
    if box_type == b"stsd" and len(body) >= _STSD_PREFIX:
        kids, trailing = _parse_children(body[_STSD_PREFIX:], visual_entries)
        if visual_entries:
            kids = [_as_visual_entry(k) for k in kids]
        return Box(box_type, children=kids, prefix=body[:_STSD_PREFIX], trailing=trailing, large=large)
    return Box(box_type, payload=body, large=large)


def _as_visual_entry(entry: Box) -> Box:
    """A video sample entry (avc1, hvc1, vp09, av01, ...): fixed fields, then child boxes."""
    raw = entry.body()
    if len(raw) < _VISUAL_ENTRY_PREFIX:
        return entry
    kids, trailing = _parse_children(raw[_VISUAL_ENTRY_PREFIX:])
    return Box(entry.type, children=kids, prefix=raw[:_VISUAL_ENTRY_PREFIX], trailing=trailing,
               large=entry.large)


def _trak_handler(trak_body: bytes) -> bytes | None:
    """The hdlr handler_type of a trak, found without building the tree (decides stsd parsing)."""
    kids, _ = _parse_children(trak_body)
    for mdia in (k for k in kids if k.type == b"mdia"):
        for hdlr in (k for k in (mdia.children or []) if k.type == b"hdlr"):
            if len(hdlr.payload) >= 12:
                return hdlr.payload[8:12]
    return None


def read_moov(path: Path) -> _Moov:
    try:
        file_size = path.stat().st_size
        with open(path, "rb") as fh:
            top = []
            try:
                for box in _iter_top_level(fh, file_size):
                    top.append(box)
            except ValueError as exc:
                if not any(b.type == b"moov" for b in top):
                    raise InputError(f"not a readable MP4/MOV file ({exc})", path) from None
            moovs = [b for b in top if b.type == b"moov"]
            if not moovs:
                raise InputError("not an MP4/MOV file (no 'moov' box)", path)
            moov = moovs[0]
            if moov.offset + moov.size > file_size:
                raise InputError("the file is truncated (its 'moov' box is cut off)", path)
            fh.seek(moov.offset + moov.header)
            body = fh.read(moov.size - moov.header)
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a video file", path) from None
    except PermissionError:
        raise InputError("cannot read the file (permission denied)", path) from None
    tree = _parse_box(b"moov", body, moov.header == 16)
    return _Moov(top, moov, tree)


def has_moov(path: str | os.PathLike) -> bool:
    """Whether the file's top-level boxes include a complete ``moov`` (False: unfinished file)."""
    path = Path(path)
    size = path.stat().st_size
    try:
        with open(path, "rb") as fh:
            for box in _iter_top_level(fh, size):
                if box.type == b"moov":
                    return box.offset + box.size <= size
    except (ValueError, struct.error):
        pass
    return False


def _video_traks(moov: Box) -> list[Box]:
    out = []
    for trak in moov.find(b"trak"):
        mdia = trak.first(b"mdia")
        hdlr = mdia.first(b"hdlr") if mdia else None
        if hdlr is not None and hdlr.payload[8:12] == b"vide":
            out.append(trak)
    return out


def _sample_entries(trak: Box) -> list[Box]:
    box: Box | None = trak
    for name in (b"mdia", b"minf", b"stbl", b"stsd"):
        box = box.first(name) if box else None
    return [e for e in (box.children or []) if e.children is not None] if box else []


# ---------------------------------------------------------------- reading


def read_spherical_metadata(path: str | os.PathLike) -> dict:
    """Both kinds of 360° metadata of the first video track: ``{"v1": {...}, "v2": {...}}``.

    Keys are present only where the file has that metadata (``{}``: a plain MP4/MOV). Raises
    :class:`InputError` for a missing file or one that is not MP4/MOV.
    """
    path = Path(path)
    moov = read_moov(path).tree
    out: dict = {}
    for trak in _video_traks(moov):
        for box in trak.find(b"uuid"):
            if box.payload[:16] == SPHERICAL_UUID:
                out["v1"] = _parse_v1_xml(box.payload[16:])
        for entry in _sample_entries(trak):
            v2 = _parse_v2(entry)
            if v2:
                out["v2"] = v2
                break
        if out:
            break
    return out


def _parse_v1_xml(data: bytes) -> dict:
    text = data.decode("utf-8", errors="replace")
    fields = {}
    for name, value in re.findall(r"<GSpherical:(\w+)>(.*?)</GSpherical:\1>", text, flags=re.S):
        fields[name] = value.strip()
    return fields


def _parse_v2(entry: Box) -> dict:
    out: dict = {}
    st3d = entry.first(b"st3d")
    if st3d is not None and len(st3d.payload) >= 5:
        mode = st3d.payload[4]
        out["stereo"] = _STEREO_NAMES.get(mode, f"unknown({mode})")
    sv3d = entry.first(b"sv3d")
    if sv3d is not None:
        svhd = sv3d.first(b"svhd")
        if svhd is not None and len(svhd.payload) >= 4:
            out["metadata_source"] = svhd.payload[4:].split(b"\0", 1)[0].decode("utf-8", "replace")
        proj = sv3d.first(b"proj")
        if proj is not None:
            prhd = proj.first(b"prhd")
            if prhd is not None and len(prhd.payload) >= 16:
                yaw, pitch, roll = struct.unpack_from(">iii", prhd.payload, 4)
                out["pose"] = {"yaw": yaw / 65536.0, "pitch": pitch / 65536.0, "roll": roll / 65536.0}
            equi = proj.first(b"equi")
            if equi is not None and len(equi.payload) >= 20:
                top, bottom, left, right = struct.unpack_from(">IIII", equi.payload, 4)
                out["projection"] = "equirectangular"
                out["bounds"] = {"top": top, "bottom": bottom, "left": left, "right": right}
            elif proj.first(b"cbmp") is not None:
                out["projection"] = "cubemap"
            elif proj.first(b"mshp") is not None:
                out["projection"] = "mesh"
            else:
                out["projection"] = "unknown"
    return out


# ---------------------------------------------------------------- writing


def _v1_box(stereo: str) -> Box:
    xml = ('<?xml version="1.0"?>'
           '<rdf:SphericalVideo\n'
           'xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#"\n'
           'xmlns:GSpherical="http://ns.google.com/videos/1.0/spherical/">'
           '<GSpherical:Spherical>true</GSpherical:Spherical>'
           '<GSpherical:Stitched>true</GSpherical:Stitched>'
           f'<GSpherical:StitchingSoftware>{METADATA_SOURCE}</GSpherical:StitchingSoftware>'
           '<GSpherical:ProjectionType>equirectangular</GSpherical:ProjectionType>'
           f'<GSpherical:StereoMode>{stereo}</GSpherical:StereoMode>'
           '</rdf:SphericalVideo>')
    return Box(b"uuid", payload=SPHERICAL_UUID + xml.encode("utf-8"))


def _full(version: int = 0, flags: int = 0) -> bytes:
    return struct.pack(">I", (version << 24) | flags)


def _v2_boxes(stereo: str) -> list[Box]:
    st3d = Box(b"st3d", payload=_full() + bytes([STEREO_MODES[stereo]]))
    svhd = Box(b"svhd", payload=_full() + METADATA_SOURCE.encode("utf-8") + b"\0")
    prhd = Box(b"prhd", payload=_full() + struct.pack(">iii", 0, 0, 0))
    equi = Box(b"equi", payload=_full() + struct.pack(">IIII", 0, 0, 0, 0))
    proj = Box(b"proj", children=[prhd, equi])
    sv3d = Box(b"sv3d", children=[svhd, proj])
    return [st3d, sv3d]


def _add_metadata(moov: Box, stereo: str, path: Path) -> None:
    traks = _video_traks(moov)
    if not traks:
        raise InputError("has no video track to tag as 360°", path)
    for trak in traks:
        entries = _sample_entries(trak)
        if not entries:
            raise InputError("its video track has no readable sample description", path)
        # Replace, never duplicate, metadata a previous run (or the camera) wrote.
        trak.children = [c for c in trak.children if not (c.type == b"uuid" and c.payload[:16] == SPHERICAL_UUID)]
        trak.children.append(_v1_box(stereo))
        for entry in entries:
            entry.children = [c for c in entry.children if c.type not in (b"st3d", b"sv3d")]
            entry.children.extend(_v2_boxes(stereo))


def _chunk_offset_boxes(moov: Box) -> list[Box]:
    out = []
    for trak in moov.find(b"trak"):
        box: Box | None = trak
        for name in (b"mdia", b"minf", b"stbl"):
            box = box.first(name) if box else None
        if box is not None:
            out.extend(box.find(b"stco", b"co64"))
    return out


def shift_chunk_offsets(moov: Box, original: dict[int, tuple[bytes, bytes]], threshold: int, delta: int) -> None:
    """Set every chunk offset >= ``threshold`` (data behind moov) to original + ``delta``."""
    for box in _chunk_offset_boxes(moov):
        src_type, src_payload = original[id(box)]
        count = struct.unpack_from(">I", src_payload, 4)[0]
        fmt = ">%dI" % count if src_type == b"stco" else ">%dQ" % count
        offsets = list(struct.unpack_from(fmt, src_payload, 8))
        shifted = [o + delta if o >= threshold else o for o in offsets]
        if src_type == b"stco" and shifted and max(shifted) > 0xFFFFFFFF:
            box.type = b"co64"
        fmt = ">%dI" % count if box.type == b"stco" else ">%dQ" % count
        box.payload = src_payload[:8] + struct.pack(fmt, *shifted)


def _patch_fragments(fh: BinaryIO, top: list[_TopBox], moov: _TopBox, delta: int) -> list[tuple[_TopBox, bytes]]:
    """Fragments behind a grown moov move too: absolute offsets inside them must follow.

    ``tfhd`` base-data-offset (when its flag 0x1 is set; FFmpeg's default fragmented layout) and
    ``mfra/tfra`` moof offsets are absolute file positions; ``sidx`` and default-base-is-moof
    offsets are relative and need nothing. Returns the boxes to write instead of copying.
    """
    patches = []
    for box in top:
        if box.offset <= moov.offset or box.type not in (b"moof", b"mfra"):
            continue
        fh.seek(box.offset + box.header)
        body = fh.read(box.size - box.header)
        if box.type == b"mfra":
            patches.append((box, Box(b"mfra", payload=_shift_tfra(body, delta),
                                     large=box.header == 16).to_bytes()))
            continue
        tree = _parse_box(b"moof", body, box.header == 16)
        changed = False
        for traf in tree.find(b"traf"):
            tfhd = traf.first(b"tfhd")
            if tfhd is not None and len(tfhd.payload) >= 16 and struct.unpack_from(">I", tfhd.payload, 0)[0] & 0x1:
                p = bytearray(tfhd.payload)
                struct.pack_into(">Q", p, 8, struct.unpack_from(">Q", p, 8)[0] + delta)
                tfhd.payload = bytes(p)
                changed = True
        if changed:
            patches.append((box, tree.to_bytes()))
    return patches


def _build(path_in: Path, stereo: str) -> tuple[_Moov, bytes, int]:
    if stereo not in STEREO_MODES:
        raise UsageError(f"stereo must be one of {sorted(STEREO_MODES)}, not {stereo!r}")
    parsed = read_moov(path_in)
    moov_box = parsed.moov
    tree = parsed.tree
    original = {id(b): (b.type, b.payload) for b in _chunk_offset_boxes(tree)}
    _add_metadata(tree, stereo, path_in)
    threshold = moov_box.offset + moov_box.size  # only data behind moov moves
    old_len = moov_box.size
    delta = 0
    for _ in range(4):  # widening stco -> co64 grows moov again; converges in <= 2 rounds
        shift_chunk_offsets(tree, original, threshold, delta)
        new = tree.to_bytes()
        if len(new) - old_len == delta:
            break
        delta = len(new) - old_len
    else:  # pragma: no cover - cannot happen with finite widening
        raise RuntimeError("chunk offsets did not converge")
    return parsed, new, delta


def _shift_tfra(data: bytes, delta: int) -> bytes:
    """mfra/tfra store absolute moof offsets: shift them like the moofs they point at."""
    tree = _parse_box(b"mfra", data, False)
    for tfra in tree.find(b"tfra"):
        p = bytearray(tfra.payload)
        version = p[0]
        lens = struct.unpack_from(">I", p, 8)[0]
        count = struct.unpack_from(">I", p, 12)[0]
        step = (16 if version == 1 else 8) + ((lens >> 4) & 3) + 1 + ((lens >> 2) & 3) + 1 + (lens & 3) + 1
        pos = 16
        for _ in range(count):
            if version == 1:
                off = struct.unpack_from(">Q", p, pos + 8)[0]
                struct.pack_into(">Q", p, pos + 8, off + delta)
            else:
                off = struct.unpack_from(">I", p, pos + 4)[0]
                struct.pack_into(">I", p, pos + 4, off + delta)
            pos += step
        tfra.payload = bytes(p)
    return tree.to_bytes()[8:]


def inject_spherical_metadata(path_in: str | os.PathLike, path_out: str | os.PathLike,
                              stereo: str = "mono") -> None:
    """Copy ``path_in`` to ``path_out`` (atomically; may be the same file) tagged as 360° V1 + V2."""
    path_in, path_out = Path(path_in), Path(path_out)
    parsed, new_moov, delta = _build(path_in, stereo)
    moov = parsed.moov
    with open(path_in, "rb") as src:
        patches = _patch_fragments(src, parsed.top, moov, delta) if delta else []
        with atomic_path(path_out) as tmp, open(tmp, "wb") as dst:
            _copy_range(src, dst, 0, moov.offset)
            dst.write(new_moov)
            pos = moov.offset + moov.size
            for box, data in patches:
                _copy_range(src, dst, pos, box.offset - pos)
                dst.write(data)
                pos = box.offset + box.size
            src.seek(pos)
            shutil.copyfileobj(src, dst, 1 << 20)


def inject_in_place(path: str | os.PathLike, stereo: str = "mono") -> None:
    """Tag a file whose ``moov`` is the last box without copying ``mdat`` (the writer's temp file).

    Not atomic by itself: meant for a temp file that is renamed into place afterwards. Falls back
    to a full copy when ``moov`` is not last.
    """
    path = Path(path)
    parsed, new_moov, _ = _build(path, stereo)
    moov = parsed.moov
    if moov is not parsed.top[-1] or moov.offset + moov.size != path.stat().st_size:
        inject_spherical_metadata(path, path, stereo)
        return
    with open(path, "r+b") as fh:
        fh.seek(moov.offset)
        fh.truncate()
        fh.write(new_moov)


def _copy_range(src: BinaryIO, dst: BinaryIO, start: int, length: int) -> None:
    src.seek(start)
    remaining = length
    while remaining > 0:
        buf = src.read(min(remaining, 1 << 20))
        if not buf:
            raise InputError("the file changed or is truncated while being copied", getattr(src, "name", None))
        dst.write(buf)
        remaining -= len(buf)
