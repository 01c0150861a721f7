"""The MCAP replay read back with the ``mcap`` reader: topics, counts, boxes, transforms, events."""

from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from sttrack.data.io import DatasetFolder, read_tracks_folder
from sttrack.view.events import GT_MISS, PR_FP, segment_events
from sttrack.view.run import write_views

FRAMES = (10, 25)


@pytest.fixture(scope="module")
def messages(sim_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap")
    write_views(sim_run["data"], {"kf": sim_run["kf"], "my tracker": sim_run["sh"]}, out,
                segments=["seg-b"], frames=FRAMES, formats=["mcap"])
    by_topic = defaultdict(list)
    with (out / "seg-b.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            by_topic[channel.topic].append((schema.name, message.log_time, decoded))
    return summary, by_topic


def _quat_matrix(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_topics_schemas_and_counts(messages):
    summary, by_topic = messages
    topics = {"/tf", "/ego", "/labels", "/detections", "/tracks/kf", "/tracks/kf/events",
              "/tracks/my_tracker", "/tracks/my_tracker/events"}
    assert set(by_topic) == topics
    assert {c.topic for c in summary.channels.values()} == topics
    for topic, msgs in by_topic.items():
        assert len(msgs) == 15, topic
        assert {m[0] for m in msgs} == {"foxglove.FrameTransform" if topic == "/tf"
                                        else "foxglove.SceneUpdate"}
    assert summary.statistics.message_count == 15 * len(topics)


def test_transforms_are_the_poses(sim_run, messages):
    _, by_topic = messages
    seg = DatasetFolder(sim_run["data"]).read_segment("seg-b")
    for k, (_, log_time, tf) in enumerate(by_topic["/tf"]):
        pose = seg.world_from_vehicle[FRAMES[0] + k]
        ts = int(seg.timestamps_micros[FRAMES[0] + k])
        assert log_time == ts * 1000
        assert tf.timestamp.seconds * 1_000_000 + tf.timestamp.nanos // 1000 == ts
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "vehicle")
        t = tf.translation
        assert np.allclose([t.x, t.y, t.z], pose[:3, 3], atol=1e-9)
        assert np.allclose(_quat_matrix(tf.rotation), pose[:3, :3], atol=1e-9)


def test_one_box_pose_size_and_arrow(sim_run, messages):
    _, by_topic = messages
    seg = DatasetFolder(sim_run["data"]).read_segment("seg-b")
    f = FRAMES[0] + 3
    lab = seg.labels.take(seg.labels.timestamps_micros == seg.timestamps_micros[f])
    update = by_topic["/labels"][3][2]
    assert [d.type for d in update.deletions] == [1]  # ALL: a frame shows only its own boxes
    entities = {e.id: e for e in update.entities}
    assert set(entities) == {f"gt/{i}" for i in lab.object_ids}
    r = int(np.argmax(np.hypot(lab.speed[:, 0], lab.speed[:, 1])))
    e = entities[f"gt/{lab.object_ids[r]}"]
    assert e.frame_id == "vehicle"
    cube = e.cubes[0]
    box = lab.boxes[r]
    assert np.allclose([cube.pose.position.x, cube.pose.position.y, cube.pose.position.z],
                       box[:3], atol=1e-9)
    assert np.allclose([cube.size.x, cube.size.y, cube.size.z], box[3:6], atol=1e-9)
    rot = _quat_matrix(cube.pose.orientation)
    assert np.isclose(np.arctan2(rot[1, 0], rot[0, 0]), box[6], atol=1e-9)
    arrow = e.arrows[0]
    a_rot = _quat_matrix(arrow.pose.orientation)
    assert np.isclose(np.arctan2(a_rot[1, 0], a_rot[0, 0]),
                      np.arctan2(lab.speed[r, 1], lab.speed[r, 0]), atol=1e-9)
    assert np.isclose(arrow.shaft_length + arrow.head_length, np.hypot(*lab.speed[r]), atol=1e-9)
    meta = {kv.key: kv.value for kv in e.metadata}
    assert meta["object_id"] == lab.object_ids[r] and meta["speed_x"] == f"{lab.speed[r, 0]:.3f}"
    assert e.texts[0].text == lab.object_ids[r]


@pytest.mark.filterwarnings("ignore:.*repeat an object_id")
def test_tracks_and_events_topics(sim_run, messages):
    _, by_topic = messages
    seg = DatasetFolder(sim_run["data"]).read_segment("seg-b")
    trk = read_tracks_folder(sim_run["kf"])["seg-b"]
    shown = seg.timestamps_micros[FRAMES[0]:FRAMES[1]]
    n_rows = [int((trk.timestamps_micros == t).sum()) for t in shown]
    assert [len(m[2].entities) for m in by_topic["/tracks/kf"]] == n_rows
    # The events topic holds what the evaluation at the manifest's cutoffs decided.
    kinds = Counter()
    for _, _, update in by_topic["/tracks/kf/events"]:
        for e in update.entities:
            kinds[{kv.key: kv.value for kv in e.metadata}["event"]] += 1
    from sttrack.view.run import best_cutoffs

    cut = best_cutoffs(sim_run["data"], {"kf": sim_run["kf"]})["kf"]
    ev = segment_events(seg.labels, trk, seg.timestamps_micros, cut)
    rows = np.isin(trk.timestamps_micros, shown)
    g = np.isin(seg.labels.timestamps_micros, shown)
    expected = {"id switch": int((ev.mismatches[rows] > 0).sum()),
                "false positive": int((ev.track_status[rows] == PR_FP).sum()),
                "miss": int((ev.gt_status[g] == GT_MISS).sum())}
    assert dict(kinds) == expected
    assert min(expected.values()) > 0
