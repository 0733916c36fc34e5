"""KHR_draco_mesh_compression: the primitive's buffer view decoded by DracoPy (Google's decoder).

Each compressed attribute is taken by its Draco unique id and given the component type and
normalization of the primitive's accessor, as the extension specifies, then dequantised like
any accessor's data.
"""
from __future__ import annotations

import DracoPy
import numpy as np

from .accessors import AccessorInfo, to_float
from .document import Document, get_dict, get_int


def _check_declared_size(doc: Document, attributes: dict, where: str) -> None:
    """The bytes the primitive's accessors declare, checked against the buffer limit before
    anything is decoded: a small compressed stream must not unpack to more than a plain buffer could
    hold (a decompression bomb)."""
    total = 0
    for semantic in attributes:
        info = AccessorInfo(doc, doc.index(attributes, semantic, "accessors", f"{where}.attributes"))
        total += info.count * info.components * info.dtype.itemsize
    if total > doc.limits.max_buffer_bytes:
        doc.fail(f"{where}: its accessors declare {total} decoded bytes, over the buffer limit of "
                 f"{doc.limits.max_buffer_bytes}")


def decode_draco(doc: Document, ext: dict, attributes: dict, where: str
                 ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """(semantic → (N, C) array, (M, 3) int64 triangles) of a compressed primitive."""
    where = f"{where}.extensions.KHR_draco_mesh_compression"
    view_index = doc.index(ext, "bufferView", "bufferViews", where, required=True)
    _check_declared_size(doc, attributes, where)
    data = bytes(doc.buffer_view(view_index)[0])
    try:
        mesh = DracoPy.decode(data)
    except Exception as exc:  # DracoPy raises several types for corrupt data
        doc.fail(f"{where}: Draco data cannot be decoded ({type(exc).__name__})")
    faces = getattr(mesh, "faces", None)
    if faces is None:
        doc.fail(f"{where}: the Draco data is a point cloud, not a mesh")
    triangles = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    points = np.asarray(mesh.points)
    if points.nbytes + triangles.nbytes > doc.limits.max_buffer_bytes:
        doc.fail(f"{where}: the Draco data decodes to {len(points)} vertices and {len(triangles)} "
                 f"triangles, over the buffer limit of {doc.limits.max_buffer_bytes} bytes")
    arrays: dict[str, np.ndarray] = {}
    ids = get_dict(doc, ext, "attributes", where)
    for semantic, uid in ids.items():
        if semantic not in attributes:
            continue
        uid = get_int(doc, ids, semantic, f"{where}.attributes")
        attr = mesh.get_attribute_by_unique_id(uid)
        if attr is None:
            doc.fail(f"{where}.attributes.{semantic}: no Draco attribute with id {uid}")
        info = AccessorInfo(doc, doc.index(attributes, semantic, "accessors", f"{where}.attributes"))
        values = np.asarray(attr["data"])
        if values.ndim != 2 or values.shape[1] != info.components:
            doc.fail(f"{where}.attributes.{semantic}: Draco gives {values.shape[-1]} components, "
                     f"the accessor {info.components}")
        values = values.astype(info.dtype)
        arrays[semantic] = values if semantic.startswith("JOINTS") else to_float(info, values)
    return arrays, triangles
