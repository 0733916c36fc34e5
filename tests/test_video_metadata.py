"""Spherical Video V1/V2 metadata: injection keeps the file valid and decodable, reading round-trips."""
from __future__ import annotations

import struct
from fractions import Fraction
from pathlib import Path

import av
import av.logging
import numpy as np
import pytest

from panocomp.engine.errors import InputError
from panocomp.engine.video import (VideoReader, VideoWriter, inject_spherical_metadata, probe_video,
                          read_spherical_metadata)
from panocomp.engine.video.spherical_metadata import SPHERICAL_UUID, Box, read_moov, shift_chunk_offsets

ALCATRAZ = Path("/work/shared/assets/video/alcatraz_walk_ricoh_640x322.mp4")
V1_EXPECTED = {"Spherical": "true", "Stitched": "true", "StitchingSoftware": "panocomp",
               "ProjectionType": "equirectangular", "StereoMode": "mono"}


def frame(i: int, w: int = 64, h: int = 32) -> np.ndarray:
    a = np.zeros((h, w, 3), np.uint8)
    a[..., 0] = (i * 23) % 256
    a[:, (i * 3) % w] = 255
    return a


def plain_mp4(path: Path, n: int = 12, options: dict | None = None, codec_opts: dict | None = None) -> Path:
    """An mp4 straight from PyAV (no metadata); ``options`` are muxer options (faststart, frag)."""
    c = av.open(str(path), "w", options=options or {})
    s = c.add_stream("libx264", rate=30)
    s.width, s.height, s.pix_fmt = 64, 32, "yuv420p"
    s.codec_context.options = {"g": "5", "preset": "fast", **(codec_opts or {})}
    for i in range(n):
        f = av.VideoFrame.from_ndarray(frame(i), format="rgb24")
        f.pts, f.time_base = i, Fraction(1, 30)
        for p in s.encode(f):
            c.mux(p)
    for p in s.encode(None):
        c.mux(p)
    c.close()
    return path


def decode_all(path: Path) -> list[np.ndarray]:
    with VideoReader(path) as r:
        return [f for _, f in r.frames()]


def walk(data: bytes, start: int = 0, end: int | None = None, depth: int = 0, out=None) -> list:
    """Independent box walker: every size must tile its parent exactly."""
    out = [] if out is None else out
    end = len(data) if end is None else end
    pos = start
    containers = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"sv3d", b"proj", b"edts", b"dinf",
                  b"moof", b"traf", b"mvex", b"mfra"}
    while pos < end:
        size, typ = struct.unpack_from(">I4s", data, pos)
        hdr = 8
        if size == 1:
            size, hdr = struct.unpack_from(">Q", data, pos + 8)[0], 16
        assert size >= hdr and pos + size <= end, (typ, pos, size, end)
        out.append((depth, typ, pos, size))
        if typ in containers:
            walk(data, pos + hdr, pos + size, depth + 1, out)
        elif typ == b"stsd":
            walk(data, pos + hdr + 8, pos + size, depth + 1, out)
        elif typ == b"avc1":
            walk(data, pos + hdr + 78, pos + size, depth + 1, out)
        pos += size
    assert pos == end
    return out


def ffmpeg_log(path: Path) -> list[tuple[int, str, str]]:
    """What FFmpeg's MP4 demuxer says while opening the file (box tree at TRACE level)."""
    old = av.logging.get_level()
    av.logging.set_level(av.logging.TRACE)
    try:
        with av.logging.Capture() as logs:
            av.open(str(path)).close()
    finally:
        av.logging.set_level(old)
    return list(logs)


@pytest.fixture(scope="module")
def tagged(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("m") / "tagged.mp4"
    with VideoWriter(path, 64, 32, 30, preset="fast") as w:
        for i in range(15):
            w.write(frame(i))
    return path


def test_writer_writes_v1_and_v2(tagged):
    meta = read_spherical_metadata(tagged)
    assert meta["v1"] == V1_EXPECTED
    v2 = meta["v2"]
    assert v2["stereo"] == "mono" and v2["projection"] == "equirectangular"
    assert v2["pose"] == {"yaw": 0.0, "pitch": 0.0, "roll": 0.0}
    assert v2["bounds"] == {"top": 0, "bottom": 0, "left": 0, "right": 0}
    assert v2["metadata_source"] == "panocomp"
    assert probe_video(tagged).spherical == meta


def test_box_layout_is_where_players_look(tagged):
    data = tagged.read_bytes()
    boxes = walk(data)
    types = [(d, t) for d, t, _, _ in boxes]
    # V1 uuid is a child of the video trak (depth 2), V2 boxes children of avc1 (depth 7)
    uuid = [b for b in boxes if b[1] == b"uuid"]
    assert len(uuid) == 1 and uuid[0][0] == 2
    assert data[uuid[0][2] + 8:uuid[0][2] + 24] == SPHERICAL_UUID
    assert (7, b"st3d") in types and (7, b"sv3d") in types
    assert (8, b"svhd") in types and (8, b"proj") in types
    assert (9, b"prhd") in types and (9, b"equi") in types
    st3d = next(b for b in boxes if b[1] == b"st3d")
    assert st3d[3] == 13 and data[st3d[2] + 12] == 0  # FullBox + uint8 mono
    equi = next(b for b in boxes if b[1] == b"equi")
    assert equi[3] == 8 + 4 + 16
    prhd = next(b for b in boxes if b[1] == b"prhd")
    assert prhd[3] == 8 + 4 + 12
    # FFmpeg's demuxer finds them in the sample entry and complains about nothing
    logs = ffmpeg_log(tagged)
    text = " ".join(m for _, _, m in logs)
    assert "type:'st3d' parent:'stsd'" in text and "type:'sv3d' parent:'stsd'" in text
    assert "type:'uuid' parent:'trak'" in text
    assert not [m for lvl, _, m in logs if lvl <= av.logging.ERROR]


def test_tagged_file_decodes_like_untagged(tmp_path):
    plain = plain_mp4(tmp_path / "plain.mp4")
    tagged = tmp_path / "tagged.mp4"
    inject_spherical_metadata(plain, tagged, stereo="top-bottom")
    meta = read_spherical_metadata(tagged)
    assert meta["v1"]["StereoMode"] == "top-bottom" and meta["v2"]["stereo"] == "top-bottom"
    a, b = decode_all(plain), decode_all(tagged)
    assert len(a) == len(b) == 12
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert read_spherical_metadata(plain) == {}
    walk(tagged.read_bytes())


@pytest.mark.parametrize("opts", [{"movflags": "faststart"},
                                  {"movflags": "frag_keyframe+empty_moov+default_base_moof"},
                                  {"movflags": "frag_keyframe+empty_moov"}],
                         ids=["moov_first", "fragmented_relative", "fragmented_absolute"])
def test_inject_when_moov_precedes_media(tmp_path, opts):
    """moov before mdat: chunk offsets must move by exactly the inserted bytes."""
    plain = plain_mp4(tmp_path / "p.mp4", options=opts)
    data = plain.read_bytes()
    assert data.index(b"moov") < data.index(b"mdat")
    if "default_base_moof" not in opts["movflags"] and "frag" in opts["movflags"]:
        tfhd = data.index(b"tfhd")  # this layout really stores absolute base-data-offsets
        assert struct.unpack_from(">I", data, tfhd + 4)[0] & 0x1
    out = tmp_path / "t.mp4"
    inject_spherical_metadata(plain, out)
    walk(out.read_bytes())
    assert read_spherical_metadata(out)["v1"] == V1_EXPECTED
    a, b = decode_all(plain), decode_all(out)
    assert len(a) == len(b) == 12 and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert probe_video(out).frame_count == 12
    raw = out.read_bytes()
    for _, typ, pos, size in walk(raw):
        if typ == b"tfra":  # random-access entries must still point at moof boxes
            for off in tfra_moof_offsets(raw[pos + 8:pos + size]):
                assert raw[off + 4:off + 8] == b"moof"


def tfra_moof_offsets(body: bytes) -> list[int]:
    version = body[0]
    sizes = struct.unpack_from(">I", body, 8)[0]
    count = struct.unpack_from(">I", body, 12)[0]
    wide = 8 if version == 1 else 4
    step = 2 * wide + sum(((sizes >> s) & 3) + 1 for s in (4, 2, 0))
    fmt = ">Q" if version == 1 else ">I"
    return [struct.unpack_from(fmt, body, 16 + k * step + wide)[0] for k in range(count)]


def test_inject_in_place_replaces_not_duplicates(tmp_path):
    path = plain_mp4(tmp_path / "p.mp4", options={"movflags": "faststart"})
    inject_spherical_metadata(path, path, stereo="mono")
    inject_spherical_metadata(path, path, stereo="left-right")
    boxes = walk(path.read_bytes())
    assert [t for _, t, _, _ in boxes].count(b"uuid") == 1
    assert [t for _, t, _, _ in boxes].count(b"st3d") == 1
    meta = read_spherical_metadata(path)
    assert meta["v2"]["stereo"] == "left-right" and meta["v1"]["StereoMode"] == "left-right"
    assert probe_video(path).projection.kind == "unknown"  # left-right stereo is not supported
    assert len(decode_all(path)) == 12
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.mp4"]


def test_co64_and_64bit_moov_size(tmp_path):
    """A moov-first file rewritten with co64 offsets and a 64-bit moov header still tags right."""
    plain = plain_mp4(tmp_path / "p.mp4", options={"movflags": "faststart"})
    parsed = read_moov(plain)
    tree = parsed.tree
    stbl = tree.first(b"trak").first(b"mdia").first(b"minf").first(b"stbl")
    stco = stbl.first(b"stco")
    count = struct.unpack_from(">I", stco.payload, 4)[0]
    offs = struct.unpack_from(">%dI" % count, stco.payload, 8)
    tree.large = True  # 64-bit moov header
    stco.type = b"co64"
    stco.payload = stco.payload[:8] + bytes(8 * count)  # sizes first, offsets once moov is final
    delta = len(tree.to_bytes()) - parsed.moov.size
    stco.payload = stco.payload[:8] + struct.pack(">%dQ" % count, *(o + delta for o in offs))
    data = plain.read_bytes()
    odd = tmp_path / "odd.mp4"
    odd.write_bytes(data[:parsed.moov.offset] + tree.to_bytes() + data[parsed.moov.offset + parsed.moov.size:])
    assert len(decode_all(odd)) == 12
    out = tmp_path / "t.mp4"
    inject_spherical_metadata(odd, out)
    raw = out.read_bytes()
    boxes = walk(raw)
    moov = next(b for b in boxes if b[1] == b"moov")
    assert struct.unpack_from(">I", raw, moov[2])[0] == 1  # still a 64-bit header
    assert b"co64" in raw and read_spherical_metadata(out)["v2"]["stereo"] == "mono"
    a, b = decode_all(plain), decode_all(out)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_stco_widens_to_co64_when_offsets_overflow():
    stco = Box(b"stco", payload=struct.pack(">II", 0, 2) + struct.pack(">II", 100, 0xFFFFFF00))
    moov = Box(b"moov", children=[Box(b"trak", children=[Box(b"mdia", children=[
        Box(b"minf", children=[Box(b"stbl", children=[stco])])])])])
    original = {id(stco): (stco.type, stco.payload)}
    shift_chunk_offsets(moov, original, threshold=1000, delta=0x200)
    assert stco.type == b"co64"
    assert struct.unpack_from(">2Q", stco.payload, 8) == (100, 0xFFFFFF00 + 0x200)


def test_writer_without_spherical(tmp_path):
    path = tmp_path / "flat.mp4"
    with VideoWriter(path, 64, 32, 30, spherical=False) as w:
        w.write(frame(0))
    assert read_spherical_metadata(path) == {}
    assert probe_video(path).spherical == {}


def test_read_metadata_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_spherical_metadata(tmp_path / "nope.mp4")
    text = tmp_path / "t.mp4"
    text.write_text("hello")
    with pytest.raises(InputError):
        read_spherical_metadata(text)
    with pytest.raises(ValueError):
        inject_spherical_metadata(text, tmp_path / "o.mp4", stereo="3d")


@pytest.mark.shared
def test_inject_into_real_fragmented_file(tmp_path):
    if not ALCATRAZ.exists():
        pytest.skip(f"{ALCATRAZ} not present")
    out = tmp_path / "alcatraz_360.mp4"
    inject_spherical_metadata(ALCATRAZ, out)
    walk(out.read_bytes())
    info = probe_video(out)
    assert info.frame_count == 1202 and info.spherical["v1"] == V1_EXPECTED
    with VideoReader(ALCATRAZ) as a, VideoReader(out) as b:
        for k in (0, 600, 1201):
            assert np.array_equal(a.read(k), b.read(k))
