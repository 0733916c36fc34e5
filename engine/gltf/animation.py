"""Node animations: channels read from the file and sampled at a time.

LINEAR lerps translation and scale and slerps rotation on the short arc; STEP holds the key at
or before the time; CUBICSPLINE is the spec's Hermite spline (tangents scaled by the key
interval), its quaternions normalised. Before the first key the first value holds, after the
last the last. Morph-target ``weights`` channels are listed in the warnings and skipped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import slerp
from .accessors import BYTE, FLOAT, SHORT, UNSIGNED_BYTE, UNSIGNED_SHORT, read_accessor
from .document import Document, get_dict, get_list, get_str
from ..geometry import safe_quaternions

PATH_COMPONENTS = {"translation": 3, "rotation": 4, "scale": 3}
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


@dataclass
class Channel:
    node: int
    path: str                 # "translation" | "rotation" | "scale"
    times: np.ndarray         # (K,) f64, non-decreasing
    values: np.ndarray        # (K, C), or (K, 3, C) for CUBICSPLINE: in-tangent, value, out-tangent
    interpolation: str


@dataclass
class Animation:
    name: str
    channels: list[Channel]
    duration: float


def read_animations(doc: Document, n_nodes: int) -> list[Animation]:
    out = []
    for ai, entry in enumerate(doc.items("animations")):
        where = f"animations[{ai}]"
        samplers = get_list(doc, entry, "samplers", where)
        channels = []
        for ci, ch in enumerate(get_list(doc, entry, "channels", where)):
            channel = _channel(doc, ch, samplers, f"{where}.channels[{ci}]", n_nodes)
            if channel is not None:
                channels.append(channel)
        duration = max((float(c.times[-1]) for c in channels), default=0.0)
        out.append(Animation(get_str(doc, entry, "name", where, ""), channels, max(duration, 0.0)))
    return out


def _channel(doc: Document, ch, samplers: list, where: str, n_nodes: int) -> Channel | None:
    if not isinstance(ch, dict):
        doc.fail(f"{where}: expected an object")
    target = get_dict(doc, ch, "target", where)
    path = get_str(doc, target, "path", f"{where}.target")
    if path == "weights":
        doc.warn(f"{where}: morph-target weights animation is ignored")
        return None
    if path not in PATH_COMPONENTS:
        doc.warn(f"{where}: target path {path!r} is not supported")
        return None
    if "node" not in target:
        return None
    node = target["node"]
    if not isinstance(node, int) or isinstance(node, bool) or not 0 <= node < n_nodes:
        doc.fail(f"{where}.target.node: {node!r} is not a node index")
    s = ch.get("sampler")
    if not isinstance(s, int) or isinstance(s, bool) or not 0 <= s < len(samplers) \
            or not isinstance(samplers[s], dict):
        doc.fail(f"{where}.sampler: {s!r} is not a sampler of this animation")
    sw = f"{where.rsplit('.', 1)[0]}.samplers[{s}]"
    sampler = samplers[s]
    interpolation = get_str(doc, sampler, "interpolation", sw, "LINEAR")
    if interpolation not in INTERPOLATIONS:
        doc.fail(f"{sw}.interpolation: {interpolation!r} is not LINEAR, STEP or CUBICSPLINE")
    times = read_accessor(doc, doc.index(sampler, "input", "accessors", sw, required=True),
                          f"{sw}.input", (("SCALAR",), (FLOAT,))).reshape(-1).astype(np.float64)
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
        doc.fail(f"{sw}.input: key times must be finite and increasing")
    c = PATH_COMPONENTS[path]
    ctypes = (FLOAT, BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT) if path == "rotation" else (FLOAT,)
    values = read_accessor(doc, doc.index(sampler, "output", "accessors", sw, required=True),
                           f"{sw}.output", ((f"VEC{c}",), ctypes)).astype(np.float64)
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    if len(values) != per_key * len(times):
        doc.fail(f"{sw}.output: {len(values)} values for {len(times)} key times "
                 f"({interpolation} needs {per_key} per key)")
    if not np.all(np.isfinite(values)):
        doc.fail(f"{sw}.output: values are not finite")
    if per_key == 3:
        values = values.reshape(len(times), 3, c)
    return Channel(node, path, times, values, interpolation)


def sample_channel(channel: Channel, time: float) -> np.ndarray:
    """The channel's value (C,) at ``time`` seconds."""
    t, v = channel.times, channel.values
    cubic = channel.interpolation == "CUBICSPLINE"
    key_values = v[:, 1] if cubic else v
    if len(t) == 1 or time <= t[0]:
        return _finish(channel, key_values[0])
    if time >= t[-1]:
        return _finish(channel, key_values[-1])
    k = int(np.searchsorted(t, time, side="right")) - 1
    dt = t[k + 1] - t[k]
    if channel.interpolation == "STEP" or dt <= 0:
        return _finish(channel, key_values[k])
    u = (time - t[k]) / dt
    if cubic:
        u2, u3 = u * u, u * u * u
        value = ((2 * u3 - 3 * u2 + 1) * v[k, 1] + (u3 - 2 * u2 + u) * dt * v[k, 2]
                 + (-2 * u3 + 3 * u2) * v[k + 1, 1] + (u3 - u2) * dt * v[k + 1, 0])
        return _finish(channel, value)
    if channel.path == "rotation":
        return slerp(safe_quaternions(v[k]), safe_quaternions(v[k + 1]), u)
    return (1 - u) * v[k] + u * v[k + 1]


def _finish(channel: Channel, value: np.ndarray) -> np.ndarray:
    return safe_quaternions(value) if channel.path == "rotation" else np.array(value, np.float64)
