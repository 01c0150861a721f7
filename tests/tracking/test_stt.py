import dataclasses

import numpy as np
import pytest

from sttrack.cli import main
from sttrack.data.io import BoxTable, DatasetFolder, read_tracks_folder
from sttrack.data.schema import TableKind
from sttrack.errors import InputError
from sttrack.model.checkpoint import load_model
from sttrack.model.modules import ModelConfig
from sttrack.tracking.base import build_tracker, track_segment
from sttrack.tracking.stt import STTConfig, STTTracker, packaged_checkpoint_path
from sttrack.training.loop import TrainConfig, train
from sttrack.training.samples import SampleConfig
from tests.training.synthetic import labelled_segment

SHIPPED = packaged_checkpoint_path()
needs_shipped = pytest.mark.skipif(not SHIPPED.is_file(), reason="no shipped checkpoint yet")


def _tiny_checkpoint(root, track_length):
    folder = DatasetFolder(root / f"data{track_length}")
    for i in range(2):
        folder.write_segment(labelled_segment(f"s{i}", frames=20, objects=5, seed=1100 + i))
    cfg = TrainConfig(model=ModelConfig(d_model=16, heads=2, ff_dim=32, tf_layers=2),
                      samples=SampleConfig(track_length=track_length, context_size=8),
                      steps=30, batch_size=32, lr=3e-3, warmup_steps=5, val_every=0,
                      checkpoint_every=0, threads=1, val_fraction=0.0)
    out = root / f"t{track_length}.pt"
    train(folder.root, out, cfg, log_dir="", progress=False, cache_dir=root / "cache")
    return out


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return _tiny_checkpoint(tmp_path_factory.mktemp("stt"), 3)


def _tracker(path, **kw):
    model, payload = load_model(path)
    return STTTracker(model, STTConfig(**kw))


def _frame(seg, i, detections=None):
    f = list(seg.frames())[i]
    return f if detections is None else dataclasses.replace(f, detections=detections)


def test_track_segment_shapes_ids_and_frames(ckpt):
    seg = labelled_segment("e2e", frames=25, objects=6, seed=7)
    tracker = _tracker(ckpt)
    assert tracker.track_length == 3  # a checkpoint trained with another T
    tracks, ms = track_segment(tracker, seg)
    assert len(ms) == 25 and len(tracks) > 0
    assert set(tracks.timestamps_micros) <= set(seg.timestamps_micros)
    for ts in np.unique(tracks.timestamps_micros):
        ids = tracks.object_ids[tracks.timestamps_micros == ts]
        assert len(set(ids)) == len(ids)
    assert np.isfinite(tracks.speed).all() and np.isfinite(tracks.accel).all()
    assert tracker.hist_rec.shape[1] == 3


def test_deterministic(ckpt):
    seg = labelled_segment("det", frames=20, objects=6, seed=8)
    a, _ = track_segment(_tracker(ckpt), seg)
    b, _ = track_segment(_tracker(ckpt), seg)
    np.testing.assert_array_equal(a.boxes, b.boxes)
    np.testing.assert_array_equal(a.speed, b.speed)
    np.testing.assert_array_equal(a.object_ids, b.object_ids)


def test_empty_frame_then_recovery(ckpt):
    seg = labelled_segment("gap", frames=8, objects=3, seed=9, fp_per_frame=0.0, miss_rate=0.0)
    tracker = _tracker(ckpt, lifecycle=STTConfig().lifecycle.replace(max_age=3, min_hits=1,
                                                                    birth_score=0.5),
                       class_birth_score=(0.0, 0.0, 0.0))
    for i in range(5):
        before = tracker.step(_frame(seg, i))
    ids_before = set(before.object_ids)
    empty = tracker.step(_frame(seg, 5, BoxTable.empty(TableKind.DETECTIONS, feature_dim=4)))
    assert len(ids_before) == 3 and len(tracker.life) == 3  # tracks coast through the frame
    assert set(empty.object_ids) <= ids_before
    assert (tracker.life.misses == 1).all()
    # the detections come back: every track takes its object's again, under its old id
    for i in (6, 7):
        after = tracker.step(_frame(seg, i))
        assert set(after.object_ids) == ids_before, i
        assert len(tracker.life) == 3 and (tracker.life.misses == 0).all(), i
    lab = seg.labels.take(seg.labels.timestamps_micros == seg.timestamps_micros[7])
    d = np.hypot(after.boxes[:, None, 0] - lab.boxes[None, :, 0],
                 after.boxes[:, None, 1] - lab.boxes[None, :, 1])
    assert (d.min(axis=1) < 1.0).all()  # on their objects, not coasting off them


def test_hundreds_of_detections(ckpt):
    seg = labelled_segment("crowd", frames=3, objects=300, seed=10, fp_per_frame=100.0)
    # (the synthetic scores are uniform in [0.6, 1]: a birth score they all pass)
    tracker = _tracker(ckpt, lifecycle=STTConfig().lifecycle.replace(birth_score=0.5),
                       class_birth_score=(0.0, 0.0, 0.0))
    for f in seg.frames():
        out = tracker.step(f)
    assert len(seg.detections) / 3 > 300
    assert len(tracker.life) > 200 and len(out) > 0


def test_no_features_and_feature_size_mismatch(ckpt):
    seg = labelled_segment("nofeat", frames=6, objects=4, seed=11)
    det = seg.detections
    no_feat = dataclasses.replace(det, features=np.full((len(det), 0), np.nan, np.float32))
    tracks, _ = track_segment(_tracker(ckpt), dataclasses.replace(seg, detections=no_feat))
    assert len(tracks) > 0
    wrong = dataclasses.replace(det, features=np.zeros((len(det), 7), np.float32))
    with pytest.raises(InputError, match="7-dim features"):
        track_segment(_tracker(ckpt), dataclasses.replace(seg, detections=wrong))
    tracks, _ = track_segment(_tracker(ckpt, use_appearance=False),
                              dataclasses.replace(seg, detections=wrong))
    assert len(tracks) > 0


def test_frames_out_of_order(ckpt):
    seg = labelled_segment("order", frames=3, objects=2, seed=12)
    tracker = _tracker(ckpt)
    tracker.step(_frame(seg, 1))
    with pytest.raises(InputError, match="strictly increasing"):
        tracker.step(_frame(seg, 0))


def test_build_with_config_and_bad_checkpoint(ckpt, tmp_path):
    cfg = tmp_path / "stt.toml"
    cfg.write_text("[stt]\nassoc_threshold = 0.6\n[stt.lifecycle]\nmin_hits = 3\n")
    tracker = build_tracker("stt", cfg, ckpt)
    assert tracker.config.assoc_threshold == 0.6 and tracker.config.lifecycle.min_hits == 3
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"nope")
    with pytest.raises(InputError, match="bad.pt"):
        build_tracker("stt", None, bad)


@needs_shipped
def test_shipped_checkpoint_end_to_end(tmp_path):
    from sttrack.data.simulate import simulate_dataset

    data = tmp_path / "data"
    simulate_dataset(data, scenes=1, frames=40, seed=1999, detector="strong", workers=1)
    main(["track", "--data", str(data), "--tracker", "stt", "--out", str(tmp_path / "tracks"),
          "--stats", str(tmp_path / "stats.json")])
    tracks = read_tracks_folder(tmp_path / "tracks")
    seg = DatasetFolder(data).read_segment(DatasetFolder(data).segment_names()[0])
    t = tracks[seg.name]
    assert len(t) > 0
    # Most confirmed tracks sit on a gt object (within 1.5 m in the same frame).
    lab = seg.labels
    near = []
    for ts in np.unique(t.timestamps_micros)[10:]:
        tb, lb = t.boxes[t.timestamps_micros == ts], lab.boxes[lab.timestamps_micros == ts]
        d = np.hypot(tb[:, None, 0] - lb[None, :, 0], tb[:, None, 1] - lb[None, :, 1])
        near.append(d.min(axis=1) < 1.5)
    assert np.concatenate(near).mean() > 0.8


@needs_shipped
def test_shipped_checkpoint_estimates_constant_velocity():
    model, _ = load_model(SHIPPED)
    f = model.config.appearance_dim
    seg = labelled_segment("cv", frames=30, objects=6, seed=13, fp_per_frame=0.0, miss_rate=0.0,
                           noise_m=0.05, feature_dim=f)
    tracker = STTTracker(model)
    frames = list(seg.frames())
    for fr in frames:
        out = tracker.step(fr)
    lab = seg.labels.take(seg.labels.timestamps_micros == frames[-1].timestamp_micros)
    d = np.hypot(out.boxes[:, None, 0] - lab.boxes[None, :, 0],
                 out.boxes[:, None, 1] - lab.boxes[None, :, 1])
    j = d.argmin(axis=1)
    assert len(out) >= 5
    # This synthetic scene has objects moving in every direction relative to the ego. The
    # ego-axes frame of the previous checkpoints had learned that the simulator's roads run along
    # the ego's axes: its velocity directions were pulled toward them (median ~13 degrees here,
    # docs/stt.md). In the track-heading frame the interim checkpoint is off by 2.4 degrees
    # (speed error median 0.40 m/s); the bounds keep a margin for the retrain.
    gt, est = lab.speed[j], out.speed
    assert np.median(np.linalg.norm(est - gt, axis=1)) < 0.6
    moving = np.linalg.norm(gt, axis=1) > 1.0
    angle = np.abs(np.angle(np.exp(1j * (np.arctan2(est[:, 1], est[:, 0])
                                         - np.arctan2(gt[:, 1], gt[:, 0])))))
    assert moving.sum() >= 4 and np.degrees(np.median(angle[moving])) < 5.0


# -- association options (two stages, track score, birth suppression) -------------------------


def _clean_run(config, frames=10, seed=21):
    """The shipped model tracks 5 clean objects for ``frames`` frames; returns tracker, frames."""
    model, _ = load_model(SHIPPED)
    seg = labelled_segment("opt", frames=frames + 2, objects=5, seed=seed, fp_per_frame=0.0,
                           miss_rate=0.0, noise_m=0.05, feature_dim=model.config.appearance_dim)
    tracker = STTTracker(model, config)
    frames_ = list(seg.frames())
    for fr in frames_[:frames]:
        tracker.step(dataclasses.replace(fr, detections=dataclasses.replace(
            fr.detections, scores=np.full(len(fr.detections), 0.9))))
    return tracker, frames_[frames]


def _with(detections, scores=None, extra=None):
    from sttrack.tracking.base import concat_tables

    det = detections if scores is None else dataclasses.replace(
        detections, scores=np.full(len(detections), scores, np.float64))
    return det if extra is None else concat_tables(TableKind.DETECTIONS, [det, extra])


@needs_shipped
@pytest.mark.parametrize(("two_stage", "born"), [(True, 0), (False, 1)],
                         ids=["two stages: low dets never start tracks", "one stage"])
def test_two_stage_low_score_updates_but_never_births(two_stage, born):
    life = STTConfig().lifecycle.replace(birth_score=0.2, min_hits=1)
    tracker, frame = _clean_run(STTConfig(lifecycle=life, two_stage=two_stage, high_score=0.5,
                                          min_score=0.1, birth_suppress_prob=0.0,
                                          class_min_score=(0.0, 0.0, 0.0), birth_min_dist_m=0.0,
                                          class_birth_score=(0.0, 0.0, 0.0)))
    ids = set(tracker.life.id_str)
    det = frame.detections
    far = det.take(np.array([0]))
    far = dataclasses.replace(far, boxes=far.boxes + np.array([30.0, 30.0, 0, 0, 0, 0, 0]))
    out = tracker.step(dataclasses.replace(frame, detections=_with(det, 0.35, _with(far, 0.35))))
    assert (tracker.life.misses[:len(ids)] == 0).all()  # every track took its low-score detection
    assert set(out.object_ids) >= ids
    assert len(tracker.life) == len(ids) + born


@needs_shipped
@pytest.mark.parametrize(("which", "born"), [("none", 1), ("its class", 0), ("other classes", 1)])
def test_class_birth_score_floors_births_of_one_class_not_updates(which, born):
    life = STTConfig().lifecycle.replace(birth_score=0.2, min_hits=1)
    model, _ = load_model(SHIPPED)
    seg = labelled_segment("opt", frames=12, objects=5, seed=21, fp_per_frame=0.0,
                           miss_rate=0.0, noise_m=0.05, feature_dim=model.config.appearance_dim)
    far_class = {1: 0, 2: 1, 4: 2}[int(seg.detections.types[0])]
    floor = {"none": (0.0, 0.0, 0.0),
             "its class": tuple(0.8 if i == far_class else 0.0 for i in range(3)),
             "other classes": tuple(0.0 if i == far_class else 0.8 for i in range(3))}[which]
    tracker, frame = _clean_run(STTConfig(lifecycle=life, two_stage=False, min_score=0.1,
                                          birth_suppress_prob=0.0, class_min_score=(0.0, 0.0, 0.0),
                                          birth_min_dist_m=0.0, class_birth_score=floor))
    ids = set(tracker.life.id_str)  # born from the 0.9-score detections of the first frames
    det = frame.detections
    far = det.take(np.array([0]))
    far = dataclasses.replace(far, boxes=far.boxes + np.array([30.0, 30.0, 0, 0, 0, 0, 0]))
    out = tracker.step(dataclasses.replace(frame, detections=_with(det, 0.5, _with(far, 0.5))))
    assert (tracker.life.misses[:len(ids)] == 0).all()  # below the floor still updates tracks
    assert set(out.object_ids) >= ids
    assert len(tracker.life) == len(ids) + born
    with pytest.raises(ValueError, match="class_birth_score"):
        STTConfig(class_birth_score=(0.0, 1.5, 0.0))


@pytest.mark.parametrize("name", ["class_min_score", "class_birth_score", "align_speed_mps"])
def test_per_class_settings_need_three_values(name):
    with pytest.raises(ValueError, match=f"{name} needs 3 values"):
        STTConfig(**{name: (0.5, 0.0)})


@needs_shipped
def test_association_score_mode():
    det_t, frame = _clean_run(STTConfig(score_mode="detection"))
    assoc_t, frame_b = _clean_run(STTConfig(score_mode="association"))
    a = det_t.step(dataclasses.replace(frame, detections=_with(frame.detections, 0.8)))
    b = assoc_t.step(dataclasses.replace(frame_b, detections=_with(frame_b.detections, 0.8)))
    assert len(a) == len(b) == 5
    np.testing.assert_allclose(a.scores, 0.8)
    assert (b.scores < 0.8).all() and (b.scores > 0.8 * STTConfig().assoc_threshold).all()


@needs_shipped
@pytest.mark.parametrize(("options", "max_born"),
                         [({}, 5), ({"birth_min_dist_m": 1.0}, 0),
                          ({"birth_suppress_prob": 0.05}, 2)],
                         ids=["no suppression: duplicates start tracks", "min distance",
                              "lost TDI match"])
def test_duplicates_do_not_start_tracks(options, max_born):
    off = {"birth_suppress_prob": 0.0, "birth_min_dist_m": 0.0}
    tracker, frame = _clean_run(STTConfig(**{**off, **options}))
    m = len(tracker.life)
    det = _with(frame.detections, 0.9)
    dup = dataclasses.replace(det, boxes=det.boxes + np.array([0.3, 0.2, 0, 0, 0, 0, 0]))
    tracker.step(dataclasses.replace(frame, detections=_with(det, None, dup)))
    born = len(tracker.life) - m
    assert born <= max_born
    if not options:
        assert born == 5  # every duplicate lost the assignment and started a track
    # (the TDI suppression relies on the model scoring the duplicate: most, not all, are)


@pytest.mark.parametrize(
    "options",
    [{"high_score": 0.05, "min_score": 0.1}, {"score_mode": "max"},
     {"birth_suppress_prob": 1.5}, {"birth_min_dist_m": -1.0}],
    ids=["high below min", "unknown score mode", "suppress prob > 1", "negative distance"],
)
def test_bad_association_options(options):
    with pytest.raises(ValueError):
        STTConfig(**options)


@needs_shipped
@pytest.mark.parametrize(("options", "fraction"),
                         [({"size_smoothing": 0.1}, 0.1), ({"size_smoothing": 1.0}, 1.0),
                          ({"box_smoothing_frames": 5, "size_smoothing": 0.0}, 0.2)],
                         ids=["exponential 0.1", "exponential 1: last detection",
                              "window of 5 detections"])
def test_written_size_smoothing(options, fraction):
    tracker, frame = _clean_run(STTConfig(**{"size_grow_smoothing": 0.0, **options}))
    before = tracker._boxes(np.arange(len(tracker.life)))[:, 3:6]
    det = _with(frame.detections, 0.9)
    # a 20 % growth: large enough to measure the filter, small enough that every track still takes
    # its own detection (the world-v2 checkpoint dropped one association at +50 %, the calibrated
    # world's at +25 %)
    growth = 1.2
    grown = dataclasses.replace(det, boxes=det.boxes * np.array([1, 1, 1, growth, growth, growth, 1]))
    tracker.step(dataclasses.replace(frame, detections=grown))
    assert (tracker.life.misses == 0).all() and len(tracker.life) == len(before)
    after = tracker._boxes(np.arange(len(tracker.life)))[:, 3:6]
    np.testing.assert_allclose(after - before, fraction * (growth - 1) * before, rtol=0.05, atol=1e-3)


def test_defaults_are_the_dev_tuned_settings():
    c = STTConfig()
    got = (c.assoc_threshold, c.min_score, c.box_smoothing_frames, c.score_mode,
           c.birth_suppress_prob, c.size_smoothing, c.two_stage, c.lifecycle.birth_score,
           c.lifecycle.min_hits, c.lifecycle.max_age, c.lifecycle.max_coast_output,
           c.lifecycle.score_decay, c.class_min_score, c.high_score, c.birth_min_dist_m,
           c.size_grow_smoothing, c.position_smoothing, c.motion_smoothing, c.class_birth_score)
    assert got == (0.05, 0.1, 10, "association", 0.2, 0.05, True, 0.5, 2, 30, 4, 0.3,
                   (0.5, 0.0, 0.0), 0.7, 0.0, 0.8, 0.5, 1.0, (0.85, 0.0, 0.0))


# -- the packed inference path against the padded training-forward formulation -----------------


def _padded_probabilities(tracker, rec, app, types, usable, t_now):
    """(M, N) probabilities the way the model was trained: every track's K nearest candidates
    padded to (M', K) and fed to ``STTModel.interact``."""
    import torch

    from sttrack.model.features import detection_features

    dt = t_now - tracker.tau_s
    s = tracker.state_w
    pred = s[:, :2] + s[:, 2:4] * dt + 0.5 * s[:, 4:6] * dt * dt
    dist = np.hypot(pred[:, None, 0] - rec[None, :, 0], pred[:, None, 1] - rec[None, :, 1])
    ok = (dist < tracker.radius) & (tracker.life.types[:, None] == types[None, :]) & usable
    active = np.flatnonzero(ok.any(axis=1))
    ok = ok[active]
    k = min(tracker.context_size, int(ok.sum(axis=1).max()))
    nearest = np.argsort(np.where(ok, dist[active], np.inf), axis=1, kind="stable")[:, :k]
    valid = np.take_along_axis(ok, nearest, axis=1)
    feats = detection_features(rec[nearest], app[nearest], np.full(nearest.shape, dt),
                               tracker.origin[active, None, :], tracker.yaw_ref[active, None])
    feats[~valid] = 0.0
    with torch.inference_mode():
        logits, _ = tracker.model.interact(tracker.query[active], torch.from_numpy(feats),
                                           torch.from_numpy(valid))
        prob = torch.sigmoid(logits).numpy().astype(np.float64)
    full = np.zeros((len(tracker.life), len(rec)))
    rows = np.broadcast_to(active[:, None], nearest.shape)
    full[rows[valid], nearest[valid]] = prob[valid]
    return full, int(ok.sum(axis=1).max())


@pytest.mark.parametrize("script", [False, True], ids=["eager", "torchscript"])
def test_packed_context_probabilities_match_padded_interact(ckpt, script):
    from sttrack.model.features import frame_free_features, world_records
    from sttrack.tracking.base import detections_in_world

    seg = labelled_segment("dense", frames=6, objects=60, seed=14, fp_per_frame=40.0,
                           feature_dim=4)
    tracker = _tracker(ckpt, torchscript=script, context_radius_m=15.0)
    frames = list(seg.frames())
    for f in frames[:-1]:
        tracker.step(f)
    f = frames[-1]
    det = detections_in_world(f)
    rec = world_records(det.boxes, det.speed, det.accel, det.types, det.scores)
    app = tracker._appearance(det.features, len(det))
    usable = det.scores >= tracker.config.min_score
    t_now = (f.timestamp_micros - tracker.first_micros) * 1e-6
    want, most = _padded_probabilities(tracker, rec, app, det.types, usable, t_now)
    got, rows, cols = tracker._probabilities(rec, frame_free_features(rec, app), det.types,
                                             usable, t_now)
    np.testing.assert_array_equal(np.lexsort((cols, rows)), np.arange(len(rows)))  # row-major
    np.testing.assert_array_equal(np.flatnonzero(got), rows * got.shape[1] + cols)
    assert most > tracker.context_size  # some contexts were cut to the K nearest
    np.testing.assert_array_equal(got > 0, want > 0)
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_torchscript_and_eager_tracks_are_identical(ckpt):
    seg = labelled_segment("ts", frames=15, objects=20, seed=15, fp_per_frame=10.0)
    a, _ = track_segment(_tracker(ckpt, torchscript=True), seg)
    b, _ = track_segment(_tracker(ckpt, torchscript=False), seg)
    np.testing.assert_array_equal(a.object_ids, b.object_ids)
    np.testing.assert_array_equal(a.boxes, b.boxes)
    np.testing.assert_array_equal(a.speed, b.speed)


def _reference_context(pred, det_xy, track_types, det_types, usable, radius, k):
    """The (M, N) formulation: stable argsort of each row's distances, first K within radius."""
    dist = np.hypot(pred[:, None, 0] - det_xy[None, :, 0], pred[:, None, 1] - det_xy[None, :, 1])
    ok = (dist < radius) & (track_types[:, None] == det_types[None, :]) & usable[None, :]
    rows, cols, slots = [], [], []
    for i in range(len(pred)):
        order = np.argsort(np.where(ok[i], dist[i], np.inf), kind="stable")[:k]
        order = order[ok[i, order]]
        rows += [i] * len(order)
        cols += list(order)
        slots += list(range(len(order)))
    return np.array(rows, int), np.array(cols, int), np.array(slots, int)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_context_pairs_match_the_dense_formulation(seed):
    from sttrack.tracking.stt import _context_pairs

    rng = np.random.default_rng(seed)
    m, n = 40, 90
    pred = rng.integers(-20, 20, (m, 2)).astype(float)  # integers: the ties below are exact
    det = rng.uniform(-20, 20, (n, 2)).round(1)
    det[:10] = pred[:10] + [3.0, 0.0]  # exact distance ties: the lower detection index first
    det[10:20] = pred[:10] - [3.0, 0.0]
    det[20] = pred[0] + [4.0, 0.0]  # exactly on the radius: outside
    track_types = rng.integers(1, 3, m)
    det_types = rng.integers(1, 3, n)
    det_types[:21] = np.r_[track_types[:10], track_types[:10], track_types[0]]
    usable = rng.random(n) > 0.1
    usable[:21] = True
    rows, cols, slot, track, active = _context_pairs(pred, det, track_types, det_types, usable,
                                                      4.0, 3)
    want = _reference_context(pred, det, track_types, det_types, usable, 4.0, 3)
    np.testing.assert_array_equal(rows, want[0])
    np.testing.assert_array_equal(cols, want[1])
    np.testing.assert_array_equal(slot, want[2])
    np.testing.assert_array_equal(active[track], rows)
    np.testing.assert_array_equal(active, np.unique(rows))
    assert 20 not in cols[rows == 0] and slot.max() == 2


def test_class_min_score_floors_one_class_only(ckpt):
    seg = labelled_segment("floor", frames=12, objects=6, seed=31, fp_per_frame=0.0, miss_rate=0.0)
    types = seg.detections.types
    assert {1, 2} <= set(np.unique(types).tolist())
    life = STTConfig().lifecycle.replace(birth_score=0.0, min_hits=1)
    base, _ = track_segment(_tracker(ckpt, lifecycle=life, min_score=0.0), seg)
    # a pedestrian floor above every score: no pedestrian track, vehicles exactly as before
    floor, _ = track_segment(_tracker(ckpt, lifecycle=life, min_score=0.0,
                                      class_min_score=(0.0, 1.0, 0.0)), seg)
    assert (base.types == 2).any() and not (floor.types == 2).any()
    veh_b, veh_f = base.types == 1, floor.types == 1
    # (equal up to float rounding: the batched network calls see fewer tracks)
    np.testing.assert_allclose(base.boxes[veh_b], floor.boxes[veh_f], atol=1e-6)
    with pytest.raises(ValueError, match="class_min_score"):
        STTConfig(class_min_score=(0.0, 1.5, 0.0))


def test_per_class_floor_candidates():
    from sttrack.tracking.tuning import STT_SEARCH_SPACE
    cand = dict(STT_SEARCH_SPACE)["class_min_score"]((0.0, 0.2, 0.0))
    assert (0.3, 0.2, 0.0) in cand and (0.0, 0.4, 0.0) in cand and (0.0, 0.2, 0.0) not in cand
    assert all(c[2] == 0.0 for c in cand)
    births = dict(STT_SEARCH_SPACE)["class_birth_score"]((0.85, 0.0, 0.0))
    assert (0.85, 0.0, 0.9) in births and (0.0, 0.0, 0.0) in births and (0.85, 0.7, 0.0) in births
    assert (0.85, 0.0, 0.0) not in births and all(sum(x > 0 for x in c) <= 2 for c in births)


def test_position_smoothing_is_an_alpha_filter_of_tsd(ckpt):
    seg = labelled_segment("pos", frames=12, objects=4, seed=33, fp_per_frame=0.0, miss_rate=0.0)
    life = STTConfig().lifecycle.replace(birth_score=0.0, min_hits=1)
    tracker = _tracker(ckpt, lifecycle=life, position_smoothing=0.4)
    frames = list(seg.frames())
    prev_pos, prev_t, prev_ids = None, None, None
    for f in frames:
        tracker.step(f)
        t_now = (f.timestamp_micros - tracker.first_micros) * 1e-6
        ids = tracker.life.id_strings(np.arange(len(tracker.life)))
        if prev_pos is not None:
            for j, i in enumerate(ids):
                if i in prev_ids:
                    k = prev_ids.index(i)
                    pred = prev_pos[k] + tracker.state_w[j, 2:4] * (t_now - prev_t)
                    np.testing.assert_allclose(tracker.pos[j], 0.4 * tracker.state_w[j, :2]
                                               + 0.6 * pred, atol=1e-9)
                else:  # a new track is written where TSD puts it
                    np.testing.assert_allclose(tracker.pos[j], tracker.state_w[j, :2])
        prev_pos, prev_t, prev_ids = tracker.pos.copy(), t_now, list(ids)
    # 1.0 writes TSD's position itself
    plain = _tracker(ckpt, lifecycle=life, position_smoothing=1.0)
    for f in frames:
        plain.step(f)
    np.testing.assert_array_equal(plain.pos, plain.state_w[:, :2])
    with pytest.raises(ValueError, match="position_smoothing"):
        STTConfig(position_smoothing=0.0)


def test_size_grows_faster_than_it_shrinks(ckpt):
    life = STTConfig().lifecycle.replace(birth_score=0.0, min_hits=1)
    tracker = _tracker(ckpt, lifecycle=life, size_smoothing=0.1, size_grow_smoothing=0.8,
                       class_min_score=(0.0, 0.0, 0.0), class_birth_score=(0.0, 0.0, 0.0))
    seg = labelled_segment("size", frames=3, objects=1, seed=34, fp_per_frame=0.0, miss_rate=0.0)
    frames = list(seg.frames())
    tracker.step(frames[0])
    assert len(tracker.life) == 1
    size0 = tracker.size[0].copy()

    def scaled(frame, factor):
        d = frame.detections
        boxes = d.boxes.copy()
        boxes[:, 3:6] = size0 * factor
        return dataclasses.replace(frame, detections=dataclasses.replace(d, boxes=boxes))

    tracker.step(scaled(frames[1], 1.5))   # larger: weight 0.8
    np.testing.assert_allclose(tracker.size[0], size0 * (0.8 * 1.5 + 0.2))
    grown = tracker.size[0].copy()
    tracker.step(scaled(frames[2], 0.5))   # smaller: weight 0.1
    np.testing.assert_allclose(tracker.size[0], 0.1 * size0 * 0.5 + 0.9 * grown)


def test_motion_smoothing_averages_the_written_motion(ckpt):
    seg = labelled_segment("mot", frames=10, objects=3, seed=35, fp_per_frame=0.0, miss_rate=0.0)
    life = STTConfig().lifecycle.replace(birth_score=0.0, min_hits=1)
    tracker = _tracker(ckpt, lifecycle=life, motion_smoothing=0.25)
    prev, prev_ids = None, None
    for f in seg.frames():
        out = tracker.step(f)
        ids = tracker.life.id_strings(np.arange(len(tracker.life)))
        if prev is not None:
            for j, i in enumerate(ids):
                expect = (0.25 * tracker.state_w[j, 2:] + 0.75 * prev[prev_ids.index(i)]
                          if i in prev_ids else tracker.state_w[j, 2:])
                np.testing.assert_allclose(tracker.motion[j], expect, atol=1e-9)
        prev, prev_ids = tracker.motion.copy(), list(ids)
    assert len(out) > 0 and np.isfinite(out.speed).all() and np.isfinite(out.accel).all()


# -- invariance to the ego's yaw (DESIGN §7) ----------------------------------------------------


def _metrics(segments, tracker_name, checkpoint=None):
    """Per class: MOTA, S-MOTA, FP, miss, mismatch (exact counts) and MOTP_S velocity /
    acceleration / position of one tracker over in-memory segments."""
    import warnings

    from sttrack.metrics.evaluate import evaluate

    tracker = build_tracker(tracker_name, None, checkpoint)
    tracks = {s.name: track_segment(tracker, s)[0] for s in segments}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = evaluate({s.name: s.labels for s in segments}, tracks).to_json()
    counts, motp = {}, {}
    for cls, v in result["classes"].items():
        counts[cls] = (v["num_objects_gt"], v["mota"], v["s_mota"], v["fp"], v["miss"],
                       v["mismatch"])
        motp[cls] = [v["motp_s"][k]["all"] for k in ("position", "velocity", "acceleration")]
    return counts, motp


@pytest.fixture(scope="module")
def rotation_split(tmp_path_factory):
    """A small simulated split (2 scenes x 60 frames) and the plain split's metrics."""
    from sttrack.data.simulate import simulate_dataset

    root = tmp_path_factory.mktemp("yaw") / "data"
    simulate_dataset(root, scenes=2, frames=60, seed=1999, detector="strong", workers=1)
    folder = DatasetFolder(root)
    segments = [folder.read_segment(n) for n in folder.segment_names()]
    return segments, {name: _metrics(segments, name) for name in ("kf", "stt")}


@needs_shipped
@pytest.mark.parametrize(("how", "degrees"),
                         [("vehicle", 35.0), ("vehicle", -120.0), ("vehicle", 90.0),
                          ("world", 60.0)],
                         ids=["ego frame +35 deg", "ego frame -120 deg", "ego frame +90 deg",
                              "world turned 60 deg"])
def test_metrics_do_not_depend_on_the_ego_yaw(rotation_split, how, degrees):
    """Rotating the vehicle frame (the world unchanged), or the world, moves no metric.

    The Kalman filter, exactly invariant, is the yardstick: its counts must not move at all.
    STT's reference frame comes from each track's own detections, so its decisions are the same
    too; only float rounding of the rotated inputs could move them (it does not on this split).
    The world-rotation case is what a frame from the world's axes would fail.
    """
    from sttrack import perturbations

    segments, plain = rotation_split
    turn = (perturbations.rotate_vehicle_frame if how == "vehicle"
            else perturbations.rotate_world)
    rotated = [turn(s, np.radians(degrees)) for s in segments]
    # the copy is really turned: boxes moved in the vehicle frame (or the poses), world unchanged
    s, r = segments[0], rotated[0]
    if how == "vehicle":
        assert np.abs(r.detections.boxes[:, :2] - s.detections.boxes[:, :2]).max() > 10.0
        frame = np.searchsorted(s.timestamps_micros, s.labels.timestamps_micros)
        centre = np.c_[s.labels.boxes[:, :3], np.ones(len(frame))]
        centre_r = np.c_[r.labels.boxes[:, :3], np.ones(len(frame))]
        np.testing.assert_allclose(np.einsum("nij,nj->ni", r.world_from_vehicle[frame], centre_r),
                                   np.einsum("nij,nj->ni", s.world_from_vehicle[frame], centre),
                                   atol=1e-9)
    else:
        assert np.abs(r.world_from_vehicle[:, :2, 3] - s.world_from_vehicle[:, :2, 3]).max() > 10
    for name in ("kf", "stt"):
        counts, motp = _metrics(rotated, name)
        assert counts == plain[name][0], name
        for cls, values in motp.items():
            np.testing.assert_allclose(values, plain[name][1][cls], atol=1e-6, err_msg=cls)
    assert plain["stt"][0]["vehicle"][0] > 500 and plain["stt"][0]["pedestrian"][0] > 500
