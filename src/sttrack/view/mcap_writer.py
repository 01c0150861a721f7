"""The MCAP replay: a scene as Foxglove protobuf messages, one topic per layer.

Topics (every message stamped with its frame's ``timestamp_micros``, in nanoseconds):

* ``/tf`` — ``foxglove.FrameTransform`` per frame: parent ``world``, child ``vehicle`` (the
  frame's ``world_from_vehicle``), so Foxglove can show the scene in either frame;
* ``/ego`` — ``foxglove.SceneUpdate``: the ego's box at the vehicle origin;
* ``/labels``, ``/detections``, ``/tracks/<name>`` — ``foxglove.SceneUpdate`` per frame: one
  entity per box in the ``vehicle`` frame (as in the files) with a cube (centre, yaw, length x
  width x height), a velocity arrow (1 s long) and a text (id, speed), and the box's class,
  score, speed, acceleration and evaluation status as metadata;
* ``/tracks/<name>/events`` — ``foxglove.SceneUpdate`` per frame: id switches (red), false
  positives (orange) and misses (magenta) at MOTA's best cutoff, with a text saying which.

Each update first deletes every entity of its topic, so a frame shows exactly its own boxes.
"""

from __future__ import annotations

import colorsys
import math
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.writer import Writer

from sttrack.data.io import BoxTable, atomic_open
from sttrack.types import ObjectType
from sttrack.view.events import GT_MISS, PR_FP, PR_MATCHED, PR_UNUSED
from sttrack.view.scene import Scene

WORLD_FRAME = "world"
VEHICLE_FRAME = "vehicle"
EGO_SIZE_M = (4.8, 2.1, 1.7)
"""Length, width and height of the ego box drawn on ``/ego``."""
_STATUS = {PR_UNUSED: "not evaluated", PR_MATCHED: "matched", PR_FP: "false positive"}


def topic_name(name: str) -> str:
    """A tracker name as a topic path component (letters, digits, ``_``, ``-`` and ``.``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"


def _stamp(timestamp_micros: int) -> Timestamp:
    return Timestamp(seconds=timestamp_micros // 1_000_000,
                     nanos=(timestamp_micros % 1_000_000) * 1000)


def _yaw_quaternion(yaw_rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2), w=math.cos(yaw_rad / 2))


def rotation_quaternion(rot: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a 3x3 rotation matrix (w ≥ 0)."""
    m = np.asarray(rot, np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    arr = np.asarray(q) / np.linalg.norm(q)
    if arr[3] < 0:
        arr = -arr
    return float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3])


def id_color(index: int, alpha: float = 0.6) -> Color:
    """A stable colour per id index (golden-angle hues, as the HTML replay)."""
    r, g, b = colorsys.hls_to_rgb(((index * 137.508) % 360) / 360, 0.58, 0.75)
    return Color(r=r, g=g, b=b, a=alpha)


_GT_COLOR = Color(r=0.9, g=0.9, b=0.9, a=0.25)
_DET_RGB = (0.35, 0.67, 1.0)
_EVENT_COLORS = {"id switch": Color(r=1.0, g=0.16, b=0.16, a=0.9),
                 "false positive": Color(r=1.0, g=0.62, b=0.1, a=0.9),
                 "miss": Color(r=1.0, g=0.24, b=0.95, a=0.9)}


def _fmt(v: float) -> str:
    return "null" if math.isnan(v) else f"{v:.3f}"


def _box_entity(ts: int, entity_id: str, box: list[float], color: Color, label: str | None,
                speed: tuple[float, float], metadata: dict[str, str], scale: float = 1.0
                ) -> SceneEntity:
    """One box as an entity: cube, velocity arrow (if any motion) and text.

    Args:
        ts: timestamp in microseconds.
        entity_id: unique within the update.
        box: the 7 box values (vehicle frame).
        color: the cube's colour (the arrow's, opaque).
        label: the text shown above the box (none if empty).
        speed: (vx, vy) ground-relative velocity, null as 0.
        metadata: key-value pairs shown by Foxglove.
        scale: size factor of the cube (event markers are drawn around their box).
    """
    x, y, z, length, width, height, yaw = box
    entity = SceneEntity(
        timestamp=_stamp(ts), frame_id=VEHICLE_FRAME, id=entity_id,
        metadata=[KeyValuePair(key=k, value=v) for k, v in metadata.items()],
        cubes=[CubePrimitive(pose=Pose(position=Vector3(x=x, y=y, z=z),
                                       orientation=_yaw_quaternion(yaw)),
                             size=Vector3(x=length * scale, y=width * scale, z=height * scale),
                             color=color)])
    norm = math.hypot(speed[0], speed[1])
    if norm > 0.05:
        entity.arrows.append(ArrowPrimitive(
            pose=Pose(position=Vector3(x=x, y=y, z=z + height / 2),
                      orientation=_yaw_quaternion(math.atan2(speed[1], speed[0]))),
            shaft_length=max(norm - 0.3, 0.05), shaft_diameter=0.1, head_length=0.3,
            head_diameter=0.3, color=Color(r=color.r, g=color.g, b=color.b, a=1.0)))
    if label:
        entity.texts.append(TextPrimitive(
            pose=Pose(position=Vector3(x=x, y=y, z=z + height / 2 + 0.5),
                      orientation=Quaternion(w=1.0)),
            billboard=True, font_size=12.0, scale_invariant=True,
            color=Color(r=1.0, g=1.0, b=1.0, a=1.0), text=label))
    return entity


def _frame_update(ts: int, entities: list[SceneEntity]) -> SceneUpdate:
    return SceneUpdate(
        deletions=[SceneEntityDeletion(timestamp=_stamp(ts), type=SceneEntityDeletion.Type.ALL)],
        entities=entities)


def _class_name(t: int) -> str:
    try:
        return ObjectType(int(t)).key
    except ValueError:
        return str(int(t))


class _Rows:
    """A table's rows as Python values (indexing numpy per row costs more than the messages)."""

    def __init__(self, table: BoxTable) -> None:
        self.boxes: list[list[float]] = table.boxes.tolist()
        self.speed: list[tuple[float, float]] = [
            (vx, vy) for vx, vy in np.nan_to_num(table.speed).tolist()]
        self.ids = None if table.object_ids is None else [str(i) for i in table.object_ids]
        classes = {t: _class_name(t) for t in np.unique(table.types).tolist()}
        scores = None if table.scores is None else table.scores.astype(np.float64).tolist()
        self.meta = []
        for r, (t, (vx, vy), (ax, ay)) in enumerate(zip(
                table.types.tolist(), table.speed.tolist(), table.accel.tolist(), strict=True)):
            meta = {"class": classes[t], "speed_x": _fmt(vx), "speed_y": _fmt(vy),
                    "accel_x": _fmt(ax), "accel_y": _fmt(ay)}
            if scores is not None:
                meta["score"] = f"{scores[r]:.3f}"
            self.meta.append(meta)


def scene_messages(scene: Scene) -> Iterator[tuple[str, object, int]]:
    """Every message of a scene's MCAP file, as ``(topic, message, timestamp_micros)``."""
    ts_all = [int(t) for t in scene.timestamps_micros]
    lab = None if scene.labels is None else _Rows(scene.labels)
    lab_off = None if scene.labels is None else scene.frame_offsets(scene.labels).tolist()
    det = _Rows(scene.detections)
    det_off = scene.frame_offsets(scene.detections).tolist()
    assert scene.detections.scores is not None
    det_color = [Color(r=_DET_RGB[0], g=_DET_RGB[1], b=_DET_RGB[2], a=0.1 + 0.6 * sc)
                 for sc in scene.detections.scores.astype(np.float64).tolist()]
    trk = [_Rows(t.tracks) for t in scene.trackers]
    trk_off = [scene.frame_offsets(t.tracks).tolist() for t in scene.trackers]
    colors = []
    for k, t in enumerate(scene.trackers):
        names: dict[str, int] = {}
        index = [names.setdefault(i, len(names)) for i in trk[k].ids or []]
        used = (np.ones(len(t.tracks), bool) if t.events is None
                else t.events.track_status != PR_UNUSED).tolist()
        # A track below the score cutoff is drawn fainter: the evaluation ignores it.
        colors.append([id_color(i, 0.6 if u else 0.2) for i, u in zip(index, used, strict=True)])
    length, width, height = EGO_SIZE_M
    ego_box = [0.0, 0.0, height / 2, length, width, height, 0.0]
    ego_color = Color(r=0.24, g=0.86, b=0.52, a=0.7)
    for f, ts in enumerate(ts_all):
        pose = scene.world_from_vehicle[f]
        qx, qy, qz, qw = rotation_quaternion(pose[:3, :3])
        yield "/tf", FrameTransform(
            timestamp=_stamp(ts), parent_frame_id=WORLD_FRAME, child_frame_id=VEHICLE_FRAME,
            translation=Vector3(x=float(pose[0, 3]), y=float(pose[1, 3]), z=float(pose[2, 3])),
            rotation=Quaternion(x=qx, y=qy, z=qz, w=qw)), ts
        yield "/ego", _frame_update(ts, [_box_entity(ts, "ego", ego_box, ego_color, None,
                                                     (0.0, 0.0), {})]), ts
        if lab is not None and lab_off is not None:
            assert lab.ids is not None
            yield "/labels", _frame_update(ts, [
                _box_entity(ts, f"gt/{lab.ids[r]}", lab.boxes[r], _GT_COLOR, lab.ids[r],
                            lab.speed[r], {"object_id": lab.ids[r], **lab.meta[r]})
                for r in range(lab_off[f], lab_off[f + 1])]), ts
        yield "/detections", _frame_update(ts, [
            _box_entity(ts, f"det/{r - det_off[f]}", det.boxes[r], det_color[r], None,
                        det.speed[r], det.meta[r])
            for r in range(det_off[f], det_off[f + 1])]), ts
        for k, tracker in enumerate(scene.trackers):
            rows, off, ev = trk[k], trk_off[k], tracker.events
            assert rows.ids is not None
            topic = f"/tracks/{topic_name(tracker.name)}"
            entities = []
            events = []
            seen: set[str] = set()
            for r in range(off[f], off[f + 1]):
                oid = rows.ids[r]
                # Entity ids must be unique per update; a duplicated track id keeps its row.
                entity_id = f"trk/{oid}" if oid not in seen else f"trk/{oid}#{r - off[f]}"
                seen.add(oid)
                meta = {"object_id": oid, **rows.meta[r]}
                if ev is not None:
                    status = int(ev.track_status[r])
                    switch = int(ev.mismatches[r]) > 0
                    meta["status"] = _STATUS[status]
                    meta["id_switch"] = "true" if switch else "false"
                    if ev.track_gt[r] >= 0 and lab is not None and lab.ids is not None:
                        meta["matched_gt"] = lab.ids[int(ev.track_gt[r])]
                    kinds = (["id switch"] if switch else []) + (
                        ["false positive"] if status == PR_FP else [])
                    for kind in kinds:
                        events.append(_box_entity(ts, f"{kind}/{r - off[f]}", rows.boxes[r],
                                                  _EVENT_COLORS[kind], f"{kind} {oid}",
                                                  (0.0, 0.0), {"event": kind, "object_id": oid},
                                                  scale=1.3))
                entities.append(_box_entity(ts, entity_id, rows.boxes[r], colors[k][r], oid,
                                            rows.speed[r], meta))
            yield topic, _frame_update(ts, entities), ts
            if ev is not None and lab is not None and lab_off is not None:
                assert lab.ids is not None
                missed = np.flatnonzero(ev.gt_status[lab_off[f]:lab_off[f + 1]] == GT_MISS)
                for r in (missed + lab_off[f]).tolist():
                    oid = lab.ids[r]
                    events.append(_box_entity(ts, f"miss/{oid}", lab.boxes[r],
                                              _EVENT_COLORS["miss"], f"miss {oid}", (0.0, 0.0),
                                              {"event": "miss", "object_id": oid}, scale=1.3))
                yield f"{topic}/events", _frame_update(ts, events), ts


def write_mcap(scene: Scene, path: str | Path) -> None:
    """Writes a scene's MCAP file atomically (a temporary name in the target folder, renamed)."""
    with atomic_open(path, "wb") as f:
        writer = Writer(f)
        for topic, message, ts in scene_messages(scene):
            writer.write_message(topic, message, log_time=ts * 1000, publish_time=ts * 1000)
        writer.finish()
