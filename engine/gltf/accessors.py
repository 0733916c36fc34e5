"""Accessors: typed, strided, sparse views into buffers, checked against their bounds.

Integer data marked ``normalized`` (and KHR_mesh_quantization's) come back as float; the caller
says which component types a semantic allows, so a bad file is refused with the accessor's name.
"""
from __future__ import annotations

import numpy as np

from .document import Document, get_bool, get_dict, get_int, get_str

BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126

COMPONENT_DTYPES = {
    BYTE: np.dtype("<i1"), UNSIGNED_BYTE: np.dtype("<u1"), SHORT: np.dtype("<i2"),
    UNSIGNED_SHORT: np.dtype("<u2"), UNSIGNED_INT: np.dtype("<u4"), FLOAT: np.dtype("<f4"),
}
TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
INDEX_TYPES = (UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT)


class AccessorInfo:
    """An accessor's declared layout, validated (no data read yet)."""

    def __init__(self, doc: Document, index: int):
        self.index = index
        self.where = where = f"accessors[{index}]"
        entry = doc.items("accessors")[index]
        self.entry = entry
        self.component_type = get_int(doc, entry, "componentType", where)
        if self.component_type not in COMPONENT_DTYPES:
            doc.fail(f"{where}.componentType: {self.component_type} is not a glTF component type")
        self.dtype = COMPONENT_DTYPES[self.component_type]
        self.type = get_str(doc, entry, "type", where)
        if self.type not in TYPE_COMPONENTS:
            doc.fail(f"{where}.type: {self.type!r} is not a glTF accessor type")
        self.components = TYPE_COMPONENTS[self.type]
        self.count = get_int(doc, entry, "count", where, lo=1)
        self.normalized = get_bool(doc, entry, "normalized", where, False)
        if self.normalized and self.component_type in (FLOAT, UNSIGNED_INT):
            doc.fail(f"{where}: normalized is only allowed for 8- and 16-bit integers")


def read_accessor(doc: Document, index: int, where: str,
                  allowed: tuple[str, tuple[int, ...]] | None = None,
                  as_float: bool = True) -> np.ndarray:
    """The accessor's elements as ``(count, components)``; normalized integers become float32
    and so do all others when ``as_float``. ``allowed`` = (types, component types) it may have."""
    info = AccessorInfo(doc, index)
    if allowed is not None:
        types, ctypes = allowed
        if info.type not in types or info.component_type not in ctypes:
            doc.fail(f"{where}: accessor {index} is {info.type}/{info.dtype.name}, expected one of "
                     f"{'/'.join(types)} with {'/'.join(COMPONENT_DTYPES[c].name for c in ctypes)}")
    data = _dense(doc, info)
    sparse = info.entry.get("sparse")
    if sparse is not None:
        data = _apply_sparse(doc, info, data, sparse)
    return to_float(info, data) if (as_float or info.normalized) else data


def to_float(info: AccessorInfo, data: np.ndarray) -> np.ndarray:
    """Dequantise: normalized integers to [0, 1] or [−1, 1], others cast."""
    if info.normalized:
        bits = info.dtype.itemsize * 8
        if info.dtype.kind == "u":
            return (data.astype(np.float32) / np.float32(2**bits - 1))
        return np.maximum(data.astype(np.float32) / np.float32(2 ** (bits - 1) - 1), -1.0)
    return data.astype(np.float32, copy=False)


def _element_layout(info: AccessorInfo) -> tuple[int, list[int]]:
    """Byte size of one element and the byte offset of each component (matrix columns of 1- and
    2-byte components are padded to 4 bytes)."""
    size = info.dtype.itemsize
    if info.type.startswith("MAT") and size < 4:
        n = int(round(info.components ** 0.5))
        column = -(-n * size // 4) * 4
        return column * n, [c * column + r * size for c in range(n) for r in range(n)]
    return size * info.components, [i * size for i in range(info.components)]


def _dense(doc: Document, info: AccessorInfo) -> np.ndarray:
    if "bufferView" not in info.entry:   # zeros (sparse or Draco data follow): capped here
        if info.count * info.components * info.dtype.itemsize > doc.limits.max_buffer_bytes:
            doc.fail(f"{info.where}: {info.count} elements without a buffer view are over the "
                     f"buffer limit")
        return np.zeros((info.count, info.components), info.dtype)
    view_index = doc.index(info.entry, "bufferView", "bufferViews", info.where)
    view, stride = doc.buffer_view(view_index)
    offset = get_int(doc, info.entry, "byteOffset", info.where, default=0)
    elem, comp_offsets = _element_layout(info)
    stride = stride or elem
    if stride < elem:
        doc.fail(f"{info.where}: bufferViews[{view_index}].byteStride {stride} is smaller than "
                 f"one element ({elem} bytes)")
    end = offset + stride * (info.count - 1) + elem
    if end > len(view):
        doc.fail(f"{info.where}: reads bytes {offset}..{end} past the end of bufferViews"
                 f"[{view_index}] ({len(view)} bytes)")
    raw = np.frombuffer(view, np.uint8, count=end - offset, offset=offset)
    contiguous = comp_offsets == [i * info.dtype.itemsize for i in range(info.components)]
    if contiguous:
        out = np.ndarray((info.count, info.components), info.dtype, raw.data, 0,
                         (stride, info.dtype.itemsize))
        return np.array(out)
    out = np.empty((info.count, info.components), info.dtype)
    for c, off in enumerate(comp_offsets):
        out[:, c] = np.ndarray((info.count,), info.dtype, raw.data, off, (stride,))
    return out


def _apply_sparse(doc: Document, info: AccessorInfo, data: np.ndarray, sparse) -> np.ndarray:
    where = f"{info.where}.sparse"
    if not isinstance(sparse, dict):
        doc.fail(f"{where}: expected an object")
    count = get_int(doc, sparse, "count", where, lo=1, hi=info.count)
    idx_entry, val_entry = get_dict(doc, sparse, "indices", where), get_dict(doc, sparse, "values", where)
    ctype = get_int(doc, idx_entry, "componentType", f"{where}.indices")
    if ctype not in INDEX_TYPES:
        doc.fail(f"{where}.indices.componentType: {ctype} is not an unsigned integer type")
    indices = _sparse_block(doc, idx_entry, f"{where}.indices", COMPONENT_DTYPES[ctype], count, 1)
    indices = indices[:, 0].astype(np.int64)
    if indices.size and (indices.max() >= info.count):
        doc.fail(f"{where}.indices: index {int(indices.max())} ≥ the accessor's count {info.count}")
    values = _sparse_block(doc, val_entry, f"{where}.values", info.dtype, count, info.components)
    data = data.copy()
    data[indices] = values
    return data


def _sparse_block(doc: Document, entry: dict, where: str, dtype: np.dtype, count: int,
                  components: int) -> np.ndarray:
    view_index = doc.index(entry, "bufferView", "bufferViews", where, required=True)
    view, _ = doc.buffer_view(view_index)
    offset = get_int(doc, entry, "byteOffset", where, default=0)
    nbytes = count * components * dtype.itemsize
    if offset + nbytes > len(view):
        doc.fail(f"{where}: reads bytes {offset}..{offset + nbytes} past the end of bufferViews"
                 f"[{view_index}] ({len(view)} bytes)")
    return np.frombuffer(view, dtype, count=count * components, offset=offset).reshape(count, components).copy()
