"""Tiny glTF 2.0 files built from numpy arrays, for the reader's tests (valid ones to check
values against, and valid ones to break on purpose)."""
from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import cv2
import numpy as np

COMPONENT_TYPES = {np.dtype("int8"): 5120, np.dtype("uint8"): 5121, np.dtype("int16"): 5122,
                   np.dtype("uint16"): 5123, np.dtype("uint32"): 5125, np.dtype("float32"): 5126}
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class GltfBuilder:
    """Accumulates JSON and one binary buffer; ``write_glb`` / ``write_gltf`` save it."""

    def __init__(self):
        self.json: dict = {"asset": {"version": "2.0"}}
        self.bin = bytearray()

    def _add(self, kind: str, entry: dict) -> int:
        self.json.setdefault(kind, []).append(entry)
        return len(self.json[kind]) - 1

    def use_extension(self, name: str, required: bool = False) -> None:
        self.json.setdefault("extensionsUsed", []).append(name)
        if required:
            self.json.setdefault("extensionsRequired", []).append(name)

    def view(self, data: bytes, stride: int | None = None) -> int:
        while len(self.bin) % 4:
            self.bin.append(0)
        entry = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if stride is not None:
            entry["byteStride"] = stride
        self.bin += data
        return self._add("bufferViews", entry)

    def accessor(self, array, normalized: bool = False, type: str | None = None,
                 stride: int | None = None, sparse: dict | None = None,
                 with_view: bool = True) -> int:
        a = np.asarray(array)
        a = a.reshape(len(a), -1)
        entry = {"componentType": COMPONENT_TYPES[a.dtype], "count": len(a),
                 "type": type or TYPES[a.shape[1]]}
        if with_view:
            data = a.tobytes()
            if stride is not None:   # interleave with padding up to the stride
                row = a.dtype.itemsize * a.shape[1]
                padded = np.zeros((len(a), stride), np.uint8)
                padded[:, :row] = np.frombuffer(data, np.uint8).reshape(len(a), row)
                data = padded.tobytes()
            entry["bufferView"] = self.view(data, stride)
        if normalized:
            entry["normalized"] = True
        if sparse is not None:
            entry["sparse"] = sparse
        if entry["type"] == "VEC3" and a.dtype == np.float32:
            entry["min"], entry["max"] = a.min(0).tolist(), a.max(0).tolist()
        return self._add("accessors", entry)

    def sparse(self, indices, values) -> dict:
        """A ``sparse`` object for ``accessor(…, sparse=…)``."""
        idx = np.asarray(indices, np.uint32)
        vals = np.asarray(values)
        return {"count": len(idx),
                "indices": {"bufferView": self.view(idx.tobytes()), "componentType": 5125},
                "values": {"bufferView": self.view(vals.tobytes())}}

    def primitive(self, positions=None, indices=None, mode: int | None = None,
                  material: int | None = None, **attributes) -> dict:
        """A primitive dict; arrays become accessors (``NORMAL=…``, ``TEXCOORD_0=…``), ints are
        taken as accessor indices."""
        attrs = {}
        if positions is not None:
            attributes["POSITION"] = positions
        for name, value in attributes.items():
            attrs[name] = value if isinstance(value, int) else self.accessor(
                np.asarray(value, np.float32) if np.asarray(value).dtype == np.float64 else value)
        prim: dict = {"attributes": attrs}
        if indices is not None:
            prim["indices"] = indices if isinstance(indices, int) else self.accessor(
                np.asarray(indices, np.uint32).reshape(-1, 1))
        if mode is not None:
            prim["mode"] = mode
        if material is not None:
            prim["material"] = material
        return prim

    def mesh(self, *primitives: dict) -> int:
        return self._add("meshes", {"primitives": list(primitives)})

    def node(self, **fields) -> int:
        return self._add("nodes", {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                   for k, v in fields.items()})

    def scene(self, roots: list[int]) -> int:
        self.json["scene"] = 0
        return self._add("scenes", {"nodes": roots})

    def material(self, **fields) -> int:
        return self._add("materials", fields)

    def png_texture(self, rgba: np.ndarray | None = None) -> int:
        """A texture of a PNG stored in a buffer view (a 4×4 grey one by default)."""
        if rgba is None:
            rgba = np.full((4, 4, 4), 128, np.uint8)
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
        image = self._add("images", {"bufferView": self.view(png.tobytes()), "mimeType": "image/png"})
        return self._add("textures", {"source": image})

    def animation(self, channels: list[tuple[int, str, np.ndarray, np.ndarray, str]]) -> int:
        samplers, chans = [], []
        for node, path, times, values, interpolation in channels:
            inp = self.accessor(np.asarray(times, np.float32).reshape(-1, 1))
            out = self.accessor(np.asarray(values, np.float32))
            samplers.append({"input": inp, "output": out, "interpolation": interpolation})
            chans.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})
        return self._add("animations", {"samplers": samplers, "channels": chans})

    def skin(self, joints: list[int], inverse_bind: np.ndarray) -> int:
        ibm = np.asarray(inverse_bind, np.float64).transpose(0, 2, 1).reshape(-1, 16)
        acc = self.accessor(ibm.astype(np.float32), type="MAT4")
        return self._add("skins", {"joints": joints, "inverseBindMatrices": acc})

    def _with_buffer(self, uri: str | None) -> dict:
        doc = json.loads(json.dumps(self.json))
        if self.bin:
            buffer = {"byteLength": len(self.bin)}
            if uri is not None:
                buffer["uri"] = uri
            doc["buffers"] = [buffer]
        return doc

    def glb_bytes(self) -> bytes:
        text = json.dumps(self._with_buffer(None)).encode()
        text += b" " * (-len(text) % 4)
        body = struct.pack("<II", len(text), 0x4E4F534A) + text
        if self.bin:
            data = bytes(self.bin) + b"\0" * (-len(self.bin) % 4)
            body += struct.pack("<II", len(data), 0x004E4942) + data
        return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body

    def write_glb(self, path: Path) -> Path:
        path.write_bytes(self.glb_bytes())
        return path

    def write_gltf(self, path: Path, bin_uri: str | None = None) -> Path:
        """A .gltf with the buffer as a data URI, or as the file ``bin_uri`` beside it."""
        if bin_uri is None:
            uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(self.bin)).decode()
        else:
            uri = bin_uri
            (path.parent / bin_uri).write_bytes(bytes(self.bin))
        path.write_text(json.dumps(self._with_buffer(uri)))
        return path


def triangle_model(b: GltfBuilder | None = None) -> GltfBuilder:
    """One indexed triangle on one node: the smallest valid model, to break in the tests."""
    b = b or GltfBuilder()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    b.node(mesh=b.mesh(b.primitive(pos, indices=[0, 1, 2])))
    b.scene([0])
    return b
