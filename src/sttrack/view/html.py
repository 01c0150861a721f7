"""The HTML replay: one self-contained file (no network), its data embedded as quantised arrays.

Every layer is struct-of-arrays over its rows, grouped by frame through ``off`` (F + 1 offsets),
in the world frame with the origin at the first shown ego position (so 32-bit integers hold
centimetres anywhere on Earth):

* ``x``, ``y`` int32 cm; ``l``, ``w`` uint16 cm; ``yaw`` int16 (``yaw_rad * 32767 / pi``);
* ``vx``, ``vy`` int16 cm/s and ``ax``, ``ay`` int16 cm/s² along the world axes
  (:data:`NULL_I16` where null; accelerations clipped to ±327 m/s²);
* ``type`` uint8 (Waymo enum), ``score`` uint8 (``round(255 * score)``), ``id`` uint32 index into
  the layer's id list;
* per tracker ``status`` uint8 (:data:`~sttrack.view.events.PR_UNUSED` / ``PR_MATCHED`` /
  ``PR_FP``, plus :data:`SWITCH_BIT` on an id switch), ``match`` int32 (row of the matched gt, -1)
  and ``gtStatus`` uint8 per gt row (:data:`~sttrack.view.events.GT_MISS`...).

The arrays are concatenated (8-byte aligned), zlib-compressed and base64-encoded into the page;
a JSON manifest names each array's dtype, byte offset and length. The page inflates them with the
browser's ``DecompressionStream`` and draws on a canvas. :func:`read_replay` decodes a page again
(tests validate the embedded data against the inputs with it).
"""

from __future__ import annotations

import base64
import json
import re
import zlib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from sttrack.data.io import BoxTable
from sttrack.types import ObjectType
from sttrack.view.scene import Scene, world_rows

FORMAT_VERSION = 1
NULL_I16 = -32768
"""Null motion value in the int16 arrays."""
SWITCH_BIT = 4
"""Set in a tracker's ``status`` on a row where the evaluation counts a mismatch (id switch)."""
YAW_SCALE = 32767.0 / np.pi
CM = 100.0
_DTYPES = {"u1": np.uint8, "u2": np.uint16, "i2": np.int16, "i4": np.int32, "u4": np.uint32}
_MANIFEST_RE = re.compile(r'<script type="application/json" id="sttrack-manifest">(.*?)</script>',
                          re.S)
_BLOB_RE = re.compile(r'<script type="application/octet-stream" id="sttrack-data">(.*?)</script>',
                      re.S)


class _Blob:
    """Concatenates typed arrays, each 8-byte aligned, and records where each lies."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.index: dict[str, list[Any]] = {}

    def add(self, name: str, values: np.ndarray, dtype: str) -> None:
        data = np.ascontiguousarray(values, dtype=np.dtype(_DTYPES[dtype]).newbyteorder("<"))
        raw = data.tobytes()
        self.index[name] = [dtype, self.size, int(data.size)]
        pad = (-len(raw)) % 8
        self.parts.append(raw + b"\0" * pad)
        self.size += len(raw) + pad

    def encoded(self) -> str:
        return base64.b64encode(zlib.compress(b"".join(self.parts), 9)).decode("ascii")


def _i16(values: np.ndarray) -> np.ndarray:
    """Quantises metres (per second...) to int16 centimetres, NaN to :data:`NULL_I16`."""
    scaled = np.round(np.clip(values * CM, -32767, 32767))
    return np.where(np.isnan(values), NULL_I16, scaled).astype(np.int16)


def _id_index(ids: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Unique ids in order of first appearance, and each row's index into them."""
    names: dict[str, int] = {}
    index = np.array([names.setdefault(str(i), len(names)) for i in ids], np.uint32)
    return list(names), index


def _add_boxes(blob: _Blob, scene: Scene, key: str, table: BoxTable, origin: np.ndarray
               ) -> dict[str, Any]:
    world = world_rows(scene, table)
    blob.add(f"{key}.off", scene.frame_offsets(table), "u4")
    blob.add(f"{key}.x", np.round((world["xy"][:, 0] - origin[0]) * CM), "i4")
    blob.add(f"{key}.y", np.round((world["xy"][:, 1] - origin[1]) * CM), "i4")
    blob.add(f"{key}.l", np.round(np.clip(table.boxes[:, 3] * CM, 1, 65535)), "u2")
    blob.add(f"{key}.w", np.round(np.clip(table.boxes[:, 4] * CM, 1, 65535)), "u2")
    blob.add(f"{key}.yaw", np.round(world["yaw"] * YAW_SCALE), "i2")
    blob.add(f"{key}.type", table.types, "u1")
    blob.add(f"{key}.vx", _i16(world["speed"][:, 0]), "i2")
    blob.add(f"{key}.vy", _i16(world["speed"][:, 1]), "i2")
    blob.add(f"{key}.ax", _i16(world["accel"][:, 0]), "i2")
    blob.add(f"{key}.ay", _i16(world["accel"][:, 1]), "i2")
    info: dict[str, Any] = {"key": key, "rows": len(table)}
    if table.scores is not None:
        blob.add(f"{key}.score", np.round(np.clip(table.scores, 0, 1) * 255), "u1")
    if table.object_ids is not None:
        ids, index = _id_index(table.object_ids)
        blob.add(f"{key}.id", index, "u4")
        info["ids"] = ids
    return info


def replay_payload(scene: Scene) -> tuple[dict[str, Any], str]:
    """The manifest and the encoded data of a scene's replay page.

    Returns:
        The JSON manifest (layers, array index, scales, trackers' cutoffs and counts) and the
        base64 text of the compressed arrays.
    """
    blob = _Blob()
    ego_xy = scene.world_from_vehicle[:, :2, 3]
    origin = np.round(ego_xy[0], 2)
    ego_yaw = np.arctan2(scene.world_from_vehicle[:, 1, 0], scene.world_from_vehicle[:, 0, 0])
    blob.add("frame.t", scene.timestamps_micros - scene.timestamps_micros[0], "i4")
    blob.add("ego.x", np.round((ego_xy[:, 0] - origin[0]) * CM), "i4")
    blob.add("ego.y", np.round((ego_xy[:, 1] - origin[1]) * CM), "i4")
    blob.add("ego.yaw", np.round(ego_yaw * YAW_SCALE), "i2")
    layers = []
    if scene.labels is not None:
        layers.append({"label": "ground truth", "kind": "labels",
                       **_add_boxes(blob, scene, "gt", scene.labels, origin)})
    layers.append({"label": "detections", "kind": "detections",
                   **_add_boxes(blob, scene, "det", scene.detections, origin)})
    for k, tracker in enumerate(scene.trackers):
        key = f"trk{k}"
        info = _add_boxes(blob, scene, key, tracker.tracks, origin)
        info.update(label=tracker.name, kind="tracks")
        ev = tracker.events
        if ev is not None:
            status = ev.track_status.astype(np.uint8) | np.where(ev.mismatches > 0, SWITCH_BIT, 0
                                                                 ).astype(np.uint8)
            blob.add(f"{key}.status", status, "u1")
            blob.add(f"{key}.match", ev.track_gt, "i4")
            blob.add(f"{key}.gtStatus", ev.gt_status, "u1")
            info["cutoffs"] = ev.cutoffs
            info["counts"] = ev.counts()
        layers.append(info)
    manifest = {
        "format": "sttrack-replay", "version": FORMAT_VERSION, "segment": scene.segment,
        "level": scene.level,
        "firstFrame": int(scene.frame_indices[0]), "numFrames": scene.num_frames,
        "t0Micros": int(scene.timestamps_micros[0]), "originM": [float(v) for v in origin],
        "scales": {"cm": CM, "yaw": YAW_SCALE, "score": 255.0, "nullI16": NULL_I16,
                   "switchBit": SWITCH_BIT},
        "classes": {str(t.value): t.key for t in ObjectType},
        "layers": layers, "arrays": blob.index,
    }
    return manifest, blob.encoded()


def render_html(scene: Scene) -> str:
    """The complete replay page of a scene."""
    manifest, data = replay_payload(scene)
    template = resources.files("sttrack.view").joinpath("replay.html").read_text("utf-8")
    # "<" cannot occur in base64; in the JSON it is escaped, so no id or name can end the
    # script element or open a comment in it.
    text = json.dumps(manifest, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    title = f"sttrack replay: {scene.segment}".replace("&", "&amp;").replace("<", "&lt;")
    return (template.replace("__STTRACK_TITLE__", title)
            .replace("__STTRACK_MANIFEST__", text).replace("__STTRACK_DATA__", data))


def read_replay(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Decodes a replay page: its manifest and its arrays (quantised, as embedded).

    Raises:
        ValueError: if the file is not a replay page.
    """
    text = Path(path).read_text("utf-8")
    m, d = _MANIFEST_RE.search(text), _BLOB_RE.search(text)
    if m is None or d is None:
        raise ValueError(f"{path}: not an sttrack replay page")
    manifest = json.loads(m.group(1))
    raw = zlib.decompress(base64.b64decode(d.group(1).strip()))
    arrays = {}
    for name, (dtype, offset, length) in manifest["arrays"].items():
        dt = np.dtype(_DTYPES[dtype]).newbyteorder("<")
        arrays[name] = np.frombuffer(raw, dtype=dt, count=length, offset=offset)
    return manifest, arrays
