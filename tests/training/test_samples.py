import numpy as np
import pytest

from sttrack.data.io import BoxTable, DatasetFolder, Segment
from sttrack.data.schema import TableKind
from sttrack.geometry.transforms import inverse_pose, make_pose, transform_boxes
from sttrack.model import features as F
from sttrack.training.samples import (
    SampleCache,
    SampleConfig,
    build_samples,
    make_batch,
    match_detections,
)
from tests.training.synthetic import labelled_segment

CAR = [4.5, 2.0, 1.6]
PED = [0.8, 0.8, 1.8]


def _hand_segment(ego_yaw_rate=0.0, extra=None):
    """Car 'a' (static in the world at (20, 0)) and pedestrian 'b' at (21.5, 0), 6 frames.

    Car detections at frames 0, 1, 3, 4, 5 (missed at 2); a false-positive car 3 m from it at
    frame 4; pedestrian detected every frame.
    """
    n = 6
    ts = 1_000_000 + 100_000 * np.arange(n)
    poses = np.stack([make_pose(1.0 * i, 0.5 * i, ego_yaw_rate * i) for i in range(n)])
    lab_t, lab_b, lab_ty, lab_id = [], [], [], []
    det_t, det_b, det_ty = [], [], []
    for i in range(n):
        vfw = inverse_pose(poses[i])
        car = transform_boxes(vfw, np.array([[20.0, 0.0, 1.0, *CAR, 0.0]]))[0]
        ped = transform_boxes(vfw, np.array([[21.5, 0.0, 1.0, *PED, 0.0]]))[0]
        lab_t += [ts[i]] * 2
        lab_b += [car, ped]
        lab_ty += [1, 2]
        lab_id += ["a", "b"]
        dets = [(ped, 2)]
        if i != 2:
            dets.append((car + [0.1, 0, 0, 0, 0, 0, 0], 1))
        if i == 4:
            dets.append((transform_boxes(vfw, np.array([[20.0, 3.0, 1.0, *CAR, 0.0]]))[0], 1))
        for b, ty in dets:
            det_t.append(ts[i])
            det_b.append(b)
            det_ty.append(ty)
    labels = BoxTable.from_columns(TableKind.LABELS, lab_t, np.array(lab_b), lab_ty,
                                   speed=np.zeros((len(lab_t), 2)), accel=np.zeros((len(lab_t), 2)),
                                   object_ids=lab_id, num_lidar_points=np.full(len(lab_t), 10))
    k = len(det_t)
    dets = BoxTable.from_columns(TableKind.DETECTIONS, det_t, np.array(det_b), det_ty,
                                 scores=np.full(k, 0.9), extra=extra(k) if extra else None)
    return Segment("hand", ts, poses, dets, labels)


def _det_frame(seg, row):
    return int(np.searchsorted(seg.timestamps_micros, seg.detections.timestamps_micros[row]))


def test_histories_gaps_contexts_and_labels():
    seg = _hand_segment()
    s = build_samples(seg, SampleConfig(track_length=3, context_size=4, max_gap_frames=2))
    car = s.types == 1
    # Car samples at t = 1..5 (t = 0 has no history).
    assert car.sum() == 5
    hist_frames = [[_det_frame(seg, r) if r >= 0 else -1 for r in row] for row in s.hist[car]]
    assert hist_frames == [[0, -1, -1], [1, 0, -1], [1, 0, -1], [3, 1, 0], [4, 3, 1]]
    ctx = s.ctx[car]
    labels = s.ctx_label[car]
    assert (ctx[1] == -1).all()  # t = 2: the car was missed, context empty of cars
    np.testing.assert_array_equal(labels.sum(axis=1), [1, 0, 1, 1, 1])
    # t = 4: own detection first (nearest), then the false positive 3 m away, labelled 0.
    assert (ctx[3] >= 0).sum() == 2 and labels[3].tolist() == [True, False, False, False]
    fp_row = ctx[3, 1]
    assert match_detections(seg, SampleConfig())[seg.labels.types == 1].tolist().count(fp_row) == 0
    # Same-type contexts: the pedestrian detection never enters a car context.
    ped_rows = np.flatnonzero(seg.detections.types == 2)
    assert not np.isin(ctx, ped_rows).any()
    ped = s.types == 2
    assert (s.ctx_label[ped].sum(axis=1) == 1).all()


def test_gap_limit_drops_stale_tracks():
    seg = _hand_segment()
    s = build_samples(seg, SampleConfig(track_length=3, max_gap_frames=0))
    # t = 3 follows a miss at t = 2: with no gap allowed that sample is dropped.
    assert (s.types == 1).sum() == 4


@pytest.mark.parametrize("yaw_rate", [0.0, 0.3], ids=["straight ego", "turning ego"])
def test_one_consistent_reference_frame(yaw_rate):
    seg = _hand_segment(ego_yaw_rate=yaw_rate)
    s = build_samples(seg, SampleConfig(track_length=3))
    car = np.flatnonzero(s.types == 1)
    b = make_batch(s, car)
    # The car is static in the world: every history detection sits at the reference point
    # (up to the detector's 0.1 m offset along the vehicle x axis of its own frame), and so does
    # the gt at t and t-1, whatever the ego does.
    pos = b["hist_features"][..., 0:2] * F.POS_SCALE_M
    assert np.abs(pos[b["hist_valid"]]).max() < 0.25
    assert np.abs(b["target_t"][:, :2]).max() < 0.15
    np.testing.assert_allclose(b["target_t"][:, 2:], 0.0, atol=1e-9)
    # Time offsets: most recent history detection at tau or earlier (gap), all <= 0.
    assert (b["hist_dt"][b["hist_valid"]] <= 1e-6).all()
    assert b["hist_dt"][1, 0] == pytest.approx(0.0) and b["hist_dt"][2, 0] == pytest.approx(-0.1)


def test_sim_columns_are_never_read(tmp_path):
    # On a simulated segment: every sim_ column the simulator writes (in detections and labels,
    # whatever their names are now) removed, or replaced by a lie, leaves the samples unchanged.
    import dataclasses

    from sttrack.data.simulate import simulate_dataset

    simulate_dataset(tmp_path / "sim", scenes=1, frames=30, seed=5, progress=False)
    folder = DatasetFolder(tmp_path / "sim")
    seg = folder.read_segment(folder.segment_names()[0])
    written = set(seg.detections.extra) | set(seg.labels.extra)
    assert {"sim_false_positive", "sim_source", "sim_object_id", "sim_visibility"} <= written
    assert seg.detections.extra["sim_false_positive"].any()  # the lies below change something

    def lie(values):
        if values.dtype == bool:
            return ~values
        if values.dtype.kind in "iuf":
            return values[::-1] * 3 + 1
        return np.roll(values, 1)

    def with_extra(make):
        return dataclasses.replace(
            seg, detections=dataclasses.replace(seg.detections, extra=make(seg.detections.extra)),
            labels=dataclasses.replace(seg.labels, extra=make(seg.labels.extra)))

    cfg = SampleConfig()
    real = build_samples(seg, cfg)
    assert len(real.hist) > 10
    for variant in (with_extra(lambda e: {}),
                    with_extra(lambda e: {k: lie(v) for k, v in e.items()})):
        got = build_samples(variant, cfg)
        for name in ("hist", "ctx", "ctx_label", "target_t", "records"):
            np.testing.assert_array_equal(getattr(got, name), getattr(real, name), err_msg=name)


@pytest.mark.parametrize("matcher", ["center", "iou"])
def test_matchers_agree_on_clean_data(matcher):
    seg = labelled_segment(frames=10, objects=5, seed=3, fp_per_frame=0.0, noise_m=0.05)
    m = match_detections(seg, SampleConfig(matcher=matcher))
    assert (m >= 0).mean() > 0.8
    det = seg.detections
    # Every match is of the same type, in the same frame.
    ok = m >= 0
    assert (det.types[m[ok]] == seg.labels.types[ok]).all()
    assert (det.timestamps_micros[m[ok]] == seg.labels.timestamps_micros[ok]).all()


def test_cache_round_trip_and_determinism(tmp_path):
    folder = DatasetFolder(tmp_path / "data")
    folder.write_segment(labelled_segment("s0", frames=15, objects=4, seed=1))
    cfg = SampleConfig(track_length=4)
    cache = SampleCache(folder.root, tmp_path / "cache", cfg)
    first = cache.get("s0")
    assert cache.path("s0").exists()
    again = SampleCache(folder.root, tmp_path / "cache", cfg).get("s0")
    fresh = build_samples(folder.read_segment("s0"), cfg)
    for name in ("hist", "ctx", "ctx_label", "target_t", "records"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
        np.testing.assert_array_equal(getattr(first, name), getattr(fresh, name))
    # A different config is a different cache file.
    assert SampleCache(folder.root, tmp_path / "cache", SampleConfig(track_length=5)).path("s0") \
        != cache.path("s0")


def test_empty_segment_yields_no_samples():
    seg = _hand_segment()
    empty = Segment("e", seg.timestamps_micros, seg.world_from_vehicle,
                    BoxTable.empty(TableKind.DETECTIONS), seg.labels)
    s = build_samples(empty, SampleConfig())
    assert len(s) == 0


def _ghost_segment():
    """Car 'a' static at world (20, 0), detected in all 6 frames; an unlabelled 'ghost' car at
    (20, 2.5) detected at frames 1, 2, 3 (a persistent false positive)."""
    n = 6
    ts = 1_000_000 + 100_000 * np.arange(n)
    poses = np.stack([make_pose(1.0 * i, 0.0, 0.0) for i in range(n)])
    lab_t, lab_b, det_t, det_b = [], [], [], []
    for i in range(n):
        vfw = inverse_pose(poses[i])
        car = transform_boxes(vfw, np.array([[20.0, 0.0, 1.0, *CAR, 0.0]]))[0]
        lab_t.append(ts[i])
        lab_b.append(car)
        det_t.append(ts[i])
        det_b.append(car)
        if 1 <= i <= 3:
            det_t.append(ts[i])
            det_b.append(transform_boxes(vfw, np.array([[20.0, 2.5, 1.0, *CAR, 0.0]]))[0])
    labels = BoxTable.from_columns(TableKind.LABELS, lab_t, np.array(lab_b), [1] * n,
                                   speed=np.zeros((n, 2)), accel=np.zeros((n, 2)),
                                   object_ids=["a"] * n, num_lidar_points=np.full(n, 50))
    k = len(det_t)
    dets = BoxTable.from_columns(TableKind.DETECTIONS, det_t, np.array(det_b), [1] * k,
                                 scores=np.full(k, 0.6), speed=np.zeros((k, 2)),
                                 accel=np.zeros((k, 2)))
    return Segment("ghost", ts, poses, dets, labels)


def test_false_positive_chains_become_false_tracks():
    seg = _ghost_segment()
    cfg = SampleConfig(track_length=3, context_size=4, max_gap_frames=2)
    s = build_samples(seg, cfg)
    false = np.isnan(s.target_t[:, 0])
    assert (~false).sum() == 5 and false.sum() == 3  # car at t = 1..5; ghost at t = 2, 3, 4
    ghost_rows = np.flatnonzero(np.abs(seg.detections.boxes[:, 1] - 2.5) < 1e-6)
    hist_frames = [[_det_frame(seg, r) if r >= 0 else -1 for r in row] for row in s.hist[false]]
    assert hist_frames == [[1, -1, -1], [2, 1, -1], [3, 2, 1]]
    assert np.isin(s.hist[false][s.hist[false] >= 0], ghost_rows).all()
    assert np.isnan(s.target_prev[false]).all()
    # t = 2, 3: the ghost's own next detection is the positive, the real car's detection (2.5 m
    # away) a negative; t = 4 (the ghost ended): nothing is its detection.
    labels, ctx = s.ctx_label[false], s.ctx[false]
    assert labels.sum(axis=1).tolist() == [1, 1, 0]
    for j in range(2):
        assert np.isin(ctx[j][labels[j]], ghost_rows).all()
        others = ctx[j][(ctx[j] >= 0) & ~labels[j]]
        assert len(others) == 1 and not np.isin(others, ghost_rows).any()
    assert (ctx[2] >= 0).sum() == 1 and not np.isin(ctx[2][ctx[2] >= 0], ghost_rows).any()
    # the gt samples do not change, and the option turns it off
    off = build_samples(seg, cfg.replace(false_tracks=False))
    assert len(off) == 5
    np.testing.assert_array_equal(off.hist, s.hist[~false])
    np.testing.assert_array_equal(off.ctx_label, s.ctx_label[~false])
    batch = make_batch(s, np.arange(len(s)))
    assert np.isnan(batch["target_t"][false]).all() and np.isfinite(batch["target_t"][~false]).all()


@pytest.mark.parametrize("change", [{"false_link_m": (1.0, -1.0, 1.0)},
                                    {"match_distance_m": (0.0, 1.0, 1.5)}])
def test_gates_must_be_positive(change):
    with pytest.raises(ValueError, match="must be > 0"):
        SampleConfig(**change)


# -- the track's own reference frame: samples do not depend on the ego's yaw -------------------


def _batch(segment, drop_motion=None):
    samples = build_samples(segment, SampleConfig(track_length=4, context_size=6))
    idx = np.arange(len(samples))
    return samples, make_batch(samples, idx, drop_motion=drop_motion)


@pytest.mark.parametrize("degrees", [35.0, -120.0], ids=["+35 deg", "-120 deg"])
def test_samples_do_not_depend_on_the_ego_yaw(degrees):
    from sttrack.perturbations import rotate_vehicle_frame

    seg = labelled_segment("yaw", frames=15, objects=6, seed=41)
    samples, want = _batch(seg)
    rotated, got = _batch(rotate_vehicle_frame(seg, np.radians(degrees)))
    assert len(samples) > 50
    np.testing.assert_array_equal(rotated.hist, samples.hist)  # the same samples
    np.testing.assert_array_equal(rotated.ctx, samples.ctx)
    for key in ("hist_features", "ctx_features", "target_t", "target_prev"):
        np.testing.assert_allclose(got[key], want[key], atol=2e-5, err_msg=key)


def test_dropped_motion_samples_use_the_frame_inference_builds_without_motion():
    """Training's motion dropout and a detector without velocity give the same features."""
    import dataclasses

    from sttrack.perturbations import without_detector_motion

    seg = labelled_segment("drop", frames=15, objects=6, seed=42)
    boxes = seg.detections.boxes.copy()
    boxes[:, 6] = np.mod(boxes[:, 6] + 2 * np.pi, 2 * np.pi) - np.pi  # every heading flipped
    seg = dataclasses.replace(seg, detections=dataclasses.replace(seg.detections, boxes=boxes))
    n = len(build_samples(seg, SampleConfig(track_length=4, context_size=6)))
    _, dropped = _batch(seg, drop_motion=np.ones(n, bool))
    _, absent = _batch(without_detector_motion(seg))
    for key in ("hist_features", "ctx_features", "target_t", "target_prev"):
        np.testing.assert_allclose(dropped[key], absent[key], atol=1e-6, err_msg=key)
    # with the detector's velocity, young tracks' frames are turned back along their course;
    # without it they keep the flipped heading (one detection: no displacement yet)
    _, kept = _batch(seg)
    differs = ~np.isclose(kept["target_t"][:, 2], dropped["target_t"][:, 2], atol=1e-3)
    assert 0 < differs.sum() < n
    np.testing.assert_allclose(kept["target_t"][differs, 2:], -dropped["target_t"][differs, 2:],
                               atol=1e-4)  # the same state seen from a frame turned by 180 deg
