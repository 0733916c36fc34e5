"""The glTF container: GLB or JSON parsed, buffers and URIs resolved, every size capped.

The file is untrusted. Everything read from it goes through this module's checks, so that a bad
file is one ``GltfError`` line naming it: GLB header and chunks against the file's real length,
URIs confined to the model's folder (no absolute paths, no ``..``, no symlink out, only regular
files), data URIs and buffers under ``GltfLimits`` before they are decoded, and typed access to
the JSON (``get_int`` …) that says which field was wrong.
"""
from __future__ import annotations

import base64
import binascii
import json
import os
import stat
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn
from urllib.parse import unquote

from ..errors import InputError

MIB = 1 << 20

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

SUPPORTED_EXTENSIONS = frozenset({
    "KHR_draco_mesh_compression",
    "KHR_mesh_quantization",
    "KHR_texture_transform",
    "KHR_materials_emissive_strength",
})


class GltfError(InputError):
    """A glTF file that cannot be used as it is (malformed, unsafe or unsupported)."""


@dataclass(frozen=True)
class GltfLimits:
    """Caps on what an untrusted file may make us allocate."""

    max_buffer_bytes: int = 256 * MIB   # one buffer, data URI or image file
    max_total_bytes: int = 1024 * MIB   # all of them together, and the model file itself
    max_image_side: int = 16384         # pixels, width and height


class Document:
    """The parsed JSON plus its resolved binary data; the only reader of the file system."""

    def __init__(self, path: Path, data: dict, glb_bin: bytes | None, limits: GltfLimits,
                 total_bytes: int):
        self.path = path
        self.folder = os.path.realpath(os.path.dirname(os.path.abspath(path)))
        self.json = data
        self.glb_bin = glb_bin
        self.limits = limits
        self.warnings: list[str] = []
        self._total = total_bytes
        self._buffers: dict[int, memoryview] = {}

    def fail(self, message: str) -> NoReturn:
        raise GltfError(message, self.path)

    def warn(self, message: str) -> None:
        if message not in self.warnings:
            self.warnings.append(message)

    # ---- JSON structure -------------------------------------------------------------------
    def items(self, kind: str) -> list[dict]:
        """The top-level array ``kind`` (``"nodes"`` …), every entry an object."""
        value = self.json.get(kind, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            self.fail(f"{kind}: expected an array of objects")
        return value

    def index(self, obj: dict, key: str, kind: str, where: str, required: bool = False) -> int | None:
        """``obj[key]`` as an index into the top-level array ``kind``."""
        if key not in obj:
            if required:
                self.fail(f"{where}.{key}: missing")
            return None
        value = obj[key]
        n = len(self.items(kind))
        if not _is_int(value) or not 0 <= value < n:
            self.fail(f"{where}.{key}: {value!r} is not an index into {kind} (0..{n - 1})")
        return value

    # ---- binary data ----------------------------------------------------------------------
    def buffer(self, index: int) -> memoryview:
        if index in self._buffers:
            return self._buffers[index]
        where = f"buffers[{index}]"
        entry = self.items("buffers")[index]
        length = get_int(self, entry, "byteLength", where, lo=1)
        if length > self.limits.max_buffer_bytes:
            self.fail(f"{where}: {length} bytes is over the limit of {self.limits.max_buffer_bytes}")
        if "uri" in entry:
            data = self.read_uri(get_str(self, entry, "uri", where), where)
        elif index == 0 and self.glb_bin is not None:
            data = self.glb_bin
        else:
            self.fail(f"{where}: no uri and no GLB binary chunk")
        if len(data) < length:
            self.fail(f"{where}: byteLength {length} but only {len(data)} bytes of data")
        view = memoryview(data)[:length]
        self._buffers[index] = view
        return view

    def buffer_view(self, index: int) -> tuple[memoryview, int | None]:
        """The bytes of ``bufferViews[index]`` and its byteStride (None when not given)."""
        where = f"bufferViews[{index}]"
        entry = self.items("bufferViews")[index]
        buf = self.buffer(self.index(entry, "buffer", "buffers", where, required=True))
        offset = get_int(self, entry, "byteOffset", where, default=0)
        length = get_int(self, entry, "byteLength", where, lo=1)
        if offset + length > len(buf):
            self.fail(f"{where}: bytes {offset}..{offset + length} are past the end of its "
                      f"buffer ({len(buf)} bytes)")
        stride = get_int(self, entry, "byteStride", where, default=None, lo=4, hi=252)
        return buf[offset:offset + length], stride

    def read_uri(self, uri: str, where: str) -> bytes:
        """A data URI decoded, or a file inside the model's folder read; both under the limits."""
        cap = self.limits.max_buffer_bytes
        if uri.startswith("data:"):
            head, sep, payload = uri.partition(",")
            if not sep or not head.endswith(";base64"):
                self.fail(f"{where}: only base64 data URIs are supported")
            if len(payload) * 3 // 4 > cap:
                self.fail(f"{where}: data URI of about {len(payload) * 3 // 4} bytes is over the "
                          f"limit of {cap}")
            try:
                data = base64.b64decode(payload, validate=True)
            except (binascii.Error, ValueError):
                self.fail(f"{where}: data URI is not valid base64")
        else:
            data = self._read_file(uri, where, cap)
        self._total += len(data)
        if self._total > self.limits.max_total_bytes:
            self.fail(f"{where}: the model's data exceed the limit of "
                      f"{self.limits.max_total_bytes} bytes in total")
        return data

    def _read_file(self, uri: str, where: str, cap: int) -> bytes:
        rel = unquote(uri)
        if ("\0" in rel or os.path.isabs(rel) or rel.startswith(("/", "\\"))
                or (len(rel) > 1 and rel[1] == ":") or "://" in rel or rel.startswith("file:")):
            self.fail(f"{where}: URI {uri!r} must be a relative path inside the model's folder")
        full = os.path.realpath(os.path.join(self.folder, rel))
        if os.path.commonpath([full, self.folder]) != self.folder:
            self.fail(f"{where}: URI {uri!r} leaves the model's folder")
        try:
            st = os.stat(full)
        except OSError:
            self.fail(f"{where}: {uri!r} not found beside the model")
        if not stat.S_ISREG(st.st_mode):
            self.fail(f"{where}: {uri!r} is not a regular file")
        if st.st_size > cap:
            self.fail(f"{where}: {uri!r} has {st.st_size} bytes, over the limit of {cap}")
        with open(full, "rb") as f:
            data = f.read(cap + 1)
        if len(data) > cap:
            self.fail(f"{where}: {uri!r} is over the limit of {cap} bytes")
        return data


def read_document(path: str | os.PathLike, limits: GltfLimits) -> Document:
    """Parse a .glb or .gltf file (by its first bytes) into a ``Document``."""
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise GltfError(f"cannot read the model ({exc.strerror})", path) from None
    if not stat.S_ISREG(st.st_mode):
        raise GltfError("not a regular file", path)
    if st.st_size > limits.max_total_bytes:
        raise GltfError(f"{st.st_size} bytes is over the limit of {limits.max_total_bytes}", path)
    raw = path.read_bytes()
    if raw[:4] == GLB_MAGIC:
        text, glb_bin = _split_glb(raw, path)
    elif path.suffix.lower() == ".glb":
        raise GltfError(f"not a GLB file (magic {raw[:4]!r}, expected b'glTF')", path)
    else:
        text, glb_bin = raw, None
    try:
        data = json.loads(text.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise GltfError(f"invalid JSON ({str(exc).splitlines()[0][:120]})", path) from None
    if not isinstance(data, dict):
        raise GltfError("the JSON is not an object", path)
    doc = Document(path, data, glb_bin, limits, len(raw))
    _check_header(doc)
    return doc


def _split_glb(raw: bytes, path: Path) -> tuple[bytes, bytes | None]:
    if len(raw) < 20:
        raise GltfError(f"truncated GLB ({len(raw)} bytes, the header needs 20)", path)
    _, version, length = struct.unpack_from("<4sII", raw, 0)
    if version != 2:
        raise GltfError(f"GLB version {version} is not supported (only 2)", path)
    if length > len(raw):
        raise GltfError(f"truncated GLB: the header says {length} bytes, the file has {len(raw)}",
                        path)
    if length < 20:
        raise GltfError(f"GLB header length {length} is too small", path)
    chunks: list[tuple[int, bytes]] = []
    pos = 12
    while pos < length:
        if pos + 8 > length:
            raise GltfError(f"GLB chunk header at byte {pos} runs past the end", path)
        size, kind = struct.unpack_from("<II", raw, pos)
        if pos + 8 + size > length:
            raise GltfError(f"GLB chunk at byte {pos} ({size} bytes) runs past the end "
                            f"({length} bytes)", path)
        chunks.append((kind, raw[pos + 8:pos + 8 + size]))
        pos += 8 + size
    if not chunks or chunks[0][0] != CHUNK_JSON:
        raise GltfError("GLB: the first chunk is not JSON", path)
    glb_bin = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == CHUNK_BIN else None
    return chunks[0][1], glb_bin


def _check_header(doc: Document) -> None:
    asset = doc.json.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str) or not version.startswith("2."):
        doc.fail(f"asset.version {version!r}: only glTF 2.x is supported")
    for key in ("extensionsRequired", "extensionsUsed"):
        value = doc.json.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            doc.fail(f"{key}: expected an array of strings")
    missing = sorted(set(doc.json.get("extensionsRequired", [])) - SUPPORTED_EXTENSIONS)
    if missing:
        doc.fail(f"requires unsupported extension(s): {', '.join(missing)}")
    for name in sorted(set(doc.json.get("extensionsUsed", [])) - SUPPORTED_EXTENSIONS):
        doc.warn(f"extension {name} is not supported and is ignored")


# ---- typed access to untrusted JSON --------------------------------------------------------
_MISSING: Any = object()


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and value == value and abs(value) != float("inf"))


def get_int(doc: Document, obj: dict, key: str, where: str, default: Any = _MISSING,
            lo: int = 0, hi: int | None = None) -> Any:
    if key not in obj:
        if default is _MISSING:
            doc.fail(f"{where}.{key}: missing")
        return default
    value = obj[key]
    if not _is_int(value) or value < lo or (hi is not None and value > hi):
        bound = f"≥ {lo}" if hi is None else f"in {lo}..{hi}"
        doc.fail(f"{where}.{key}: expected an integer {bound}, got {value!r}"[:200])
    return value


def get_number(doc: Document, obj: dict, key: str, where: str, default: float,
               lo: float = -float("inf"), hi: float = float("inf")) -> float:
    value = obj.get(key, default)
    if not _is_number(value) or not lo <= value <= hi:
        doc.fail(f"{where}.{key}: expected a number in [{lo}, {hi}], got {value!r}"[:200])
    return float(value)


def get_numbers(doc: Document, obj: dict, key: str, where: str, n: int,
                default: list[float] | None) -> list[float] | None:
    if key not in obj:
        return default
    value = obj[key]
    if not isinstance(value, list) or len(value) != n or not all(_is_number(v) for v in value):
        doc.fail(f"{where}.{key}: expected {n} numbers, got {value!r}"[:200])
    return [float(v) for v in value]


def get_str(doc: Document, obj: dict, key: str, where: str, default: Any = _MISSING) -> Any:
    if key not in obj:
        if default is _MISSING:
            doc.fail(f"{where}.{key}: missing")
        return default
    value = obj[key]
    if not isinstance(value, str):
        doc.fail(f"{where}.{key}: expected a string, got {value!r}"[:200])
    return value


def get_bool(doc: Document, obj: dict, key: str, where: str, default: bool) -> bool:
    value = obj.get(key, default)
    if not isinstance(value, bool):
        doc.fail(f"{where}.{key}: expected true or false, got {value!r}"[:200])
    return value


def get_dict(doc: Document, obj: dict, key: str, where: str) -> dict:
    value = obj.get(key, {})
    if not isinstance(value, dict):
        doc.fail(f"{where}.{key}: expected an object")
    return value


def get_list(doc: Document, obj: dict, key: str, where: str) -> list:
    value = obj.get(key, [])
    if not isinstance(value, list):
        doc.fail(f"{where}.{key}: expected an array")
    return value
