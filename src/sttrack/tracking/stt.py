"""The online STT tracker (paper §III-D, DESIGN §7), ``sttrack track --tracker stt``.

Per frame t, batched over all M live tracks (no per-track Python loop):

1. **Context.** Each track's cached state at the previous frame (from TSD) is extrapolated to t
   (constant acceleration); the frame's detections of the same type within ``context_radius_m``
   of that prediction, at most K nearest, are its context set.
2. **TDI.** One batched call: every track's cached query cross-attends to its context detections
   (features from :func:`sttrack.model.features.detection_features`, in the track's reference
   frame of the previous frame — its origin and axis from its own detections
   (:func:`sttrack.model.features.reference_yaw`), exactly as in training: the ego's yaw never
   enters) and gives association probabilities.
   The features' frame-free columns are computed once per detection and kept with the track
   histories; each frame writes only the reference-frame columns.
3. **Assignment.** The probabilities fill an (M, N) matrix (zero outside the contexts); a
   class-gated Hungarian assignment on ``1 - probability`` keeps pairs above
   ``assoc_threshold`` (:func:`sttrack.tracking.association.assign_pairs` on the context pairs,
   the only candidates).
4. **Life cycle** (:class:`sttrack.tracking.lifecycle.Lifecycle`): matched tracks append the
   detection to their history; unmatched tracks coast (and die after ``max_age`` misses);
   unmatched detections above the birth score start tracks (with zero velocity and acceleration
   as in the paper if ``new_track_zero_motion``, else with TSD's state from that one detection).
5. **New queries.** DE + TF over every track's history with the query time t (one batched call)
   give the queries cached for the next frame, and TSD on them gives the written state at t
   (the paper: TSD on the updated query is slightly better than TDI's state).

Tracking runs in the world frame (:func:`sttrack.tracking.base.detections_in_world`), and
:func:`sttrack.tracking.base.tracks_table` writes vehicle-frame boxes and motion. The written box
takes x, y from the state, and z, size and heading axis averaged over the track's last few
detections (the heading turned toward the estimated velocity for moving tracks).

The network runs through :class:`sttrack.model.modules.STTInference` (the training forward's math
rearranged for small batches: only valid (track, context detection) pairs are packed into TDI;
TorchScript unless ``torchscript = false``).
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import numba
import numpy as np
import torch

from sttrack.data.io import BoxTable, Frame
from sttrack.errors import InputError
from sttrack.model.checkpoint import load_model
from sttrack.model.features import (
    WORLD_DIM,
    feature_dim,
    frame_free_rows,
    history_frame_features,
    pair_frame_features,
    states_to_world_rows,
    world_records,
)
from sttrack.model.modules import STTModel, inference_module
from sttrack.tracking.association import assign_pairs
from sttrack.tracking.base import check_frame_order, detections_in_world, tracks_table
from sttrack.tracking.kalman import flip_towards
from sttrack.tracking.lifecycle import Lifecycle, LifecycleConfig
from sttrack.types import FrozenConfig, ObjectType

DEFAULT_CHECKPOINT = "stt_default.pt"
SCORE_MODES = ("detection", "association")


def packaged_checkpoint_path() -> Path:
    """The checkpoint shipped in the package (``sttrack/resources/stt_default.pt``)."""
    return Path(str(resources.files("sttrack") / "resources" / DEFAULT_CHECKPOINT))


@numba.njit(cache=True)
def _context_pairs(pred: np.ndarray, det_xy: np.ndarray, track_types: np.ndarray,
                   det_types: np.ndarray, usable: np.ndarray, radius: float, k: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each track's context: its at most K nearest usable detections of its type within radius.

    A sweep over the detections sorted by x (each track scans only |dx| <= radius) instead of
    (M, N) distance arrays, which were ~5% of a step. Nearest first by ``np.hypot`` distance,
    ties by detection index (a stable sort of the row).

    Args:
        pred: (M, 2) predicted track positions.
        det_xy: (N, 2) detection positions.
        track_types: (M,) track types.
        det_types: (N,) detection types.
        usable: (N,) bool, detections that may join a context.
        radius: context radius (strict: distance < radius).
        k: K, the most detections per context.

    Returns:
        (P,) track, (P,) detection and (P,) slot (rank in the context) of every pair, by track
        then rank; (P,) each pair's index into the (A,) tracks that have a context.
    """
    m, n = pred.shape[0], det_xy.shape[0]
    order = np.argsort(det_xy[:, 0])
    xs = det_xy[order, 0]
    reach = radius * (1.0 + 1e-6)  # the window and the squared test only pre-select
    cap = m * min(k, n)
    rows = np.empty(cap, np.int64)
    cols = np.empty(cap, np.int64)
    slot = np.empty(cap, np.int64)
    track = np.empty(cap, np.int64)
    active = np.empty(m, np.int64)
    row_j = np.empty(n, np.int64)
    row_d = np.empty(n)
    count = 0
    a = 0
    for i in range(m):
        lo = np.searchsorted(xs, pred[i, 0] - reach)
        hi = np.searchsorted(xs, pred[i, 0] + reach, side="right")
        row_n = 0
        for q in range(lo, hi):
            j = order[q]
            if not usable[j] or det_types[j] != track_types[i]:
                continue
            dx = pred[i, 0] - det_xy[j, 0]
            dy = pred[i, 1] - det_xy[j, 1]
            if dx * dx + dy * dy >= reach * reach:
                continue
            d = np.hypot(dx, dy)
            if not d < radius:
                continue
            p = row_n
            while p > 0 and (row_d[p - 1] > d or (row_d[p - 1] == d and row_j[p - 1] > j)):
                row_d[p] = row_d[p - 1]
                row_j[p] = row_j[p - 1]
                p -= 1
            row_d[p] = d
            row_j[p] = j
            row_n += 1
        take = min(row_n, k)
        if take == 0:
            continue
        for p in range(take):
            rows[count] = i
            cols[count] = row_j[p]
            slot[count] = p
            track[count] = a
            count += 1
        active[a] = i
        a += 1
    return rows[:count], cols[:count], slot[:count], track[:count], active[:a]


@numba.njit(cache=True)
def _box_averages(hist_rec: np.ndarray, hist_valid: np.ndarray, index: np.ndarray, w: int,
                  boxes: np.ndarray) -> np.ndarray:
    """The written boxes' z and size (mean) and heading axis over the last ``w`` detections.

    One pass per track instead of ~15 numpy calls over (K, w) slices (they were ~4 % of a step).

    Args:
        hist_rec: (M, T, 13) history records, most recent first.
        hist_valid: (M, T) bool.
        index: (K,) tracks to write.
        w: history slots averaged (<= T).
        boxes: (K, 7) output; columns 2-5 (z, length, width, height) are written.

    Returns:
        (K,) heading axis in (-pi/2, pi/2]: half the angle of the summed doubled headings.
    """
    axis = np.empty(len(index))
    for r in range(len(index)):
        i = index[r]
        n = 0.0
        acc = np.zeros(4)
        s2 = 0.0
        c2 = 0.0
        for j in range(w):
            if hist_valid[i, j]:
                n += 1.0
                for c in range(4):
                    acc[c] += hist_rec[i, j, 2 + c]
                s2 += np.sin(2.0 * hist_rec[i, j, 6])
                c2 += np.cos(2.0 * hist_rec[i, j, 6])
        n = max(n, 1.0)
        for c in range(4):
            boxes[r, 2 + c] = acc[c] / n
        axis[r] = 0.5 * np.arctan2(s2, c2)
    return axis


@numba.njit(cache=True)
def _append_detections(hist_rec: np.ndarray, hist_static: np.ndarray, hist_time: np.ndarray,
                       hist_valid: np.ndarray, size: np.ndarray, ti: np.ndarray, di: np.ndarray,
                       rec: np.ndarray, static: np.ndarray, t_now: float, alpha: float,
                       grow: float) -> None:
    """Matched tracks take their detections: history shifted by one slot, size averaged.

    In place, for each pair r: track ``ti[r]``'s history slots move back by one (the oldest drops
    out) and slot 0 gets detection ``di[r]`` at ``t_now``; its size moves toward the detection's
    by the weight ``alpha``, or ``grow`` (if > 0) for components where the detection is larger
    (boxes shrink under occlusion and in partial views: grow faster). The numpy expressions
    ``arr[ti, 1:] = arr[ti, :-1]; arr[ti, 0] = value`` and ``size[ti] = a * new + (1 - a) *
    size[ti]``, value for value, in one pass (the tracks of ``ti`` are distinct).

    Args:
        hist_rec: (M, T, 13) history records, most recent first.
        hist_static: (M, T, C) their frame-free features.
        hist_time: (M, T) their times, seconds.
        hist_valid: (M, T) bool.
        size: (M, 3) smoothed sizes.
        ti: (K,) matched tracks.
        di: (K,) their detections.
        rec: (N, 13) the frame's detection records.
        static: (N, C) their frame-free features.
        t_now: the frame's time, seconds.
        alpha: size weight of a new detection.
        grow: weight where the detection is larger (0: ``alpha``).
    """
    t = hist_rec.shape[1]
    for r in range(len(ti)):
        i, j = ti[r], di[r]
        for slot in range(t - 1, 0, -1):
            hist_rec[i, slot] = hist_rec[i, slot - 1]
            hist_static[i, slot] = hist_static[i, slot - 1]
            hist_time[i, slot] = hist_time[i, slot - 1]
            hist_valid[i, slot] = hist_valid[i, slot - 1]
        hist_rec[i, 0] = rec[j]
        hist_static[i, 0] = static[j]
        hist_time[i, 0] = t_now
        hist_valid[i, 0] = True
        for c in range(3):
            a = grow if grow > 0.0 and rec[j, 3 + c] > size[i, c] else alpha
            size[i, c] = a * rec[j, 3 + c] + (1.0 - a) * size[i, c]


@dataclasses.dataclass(frozen=True)
class STTConfig(FrozenConfig):
    """Settings of the online STT tracker (TOML table ``[stt]``).

    Attributes:
        lifecycle: birth, confirmation, coasting and death.
        assoc_threshold: lowest association probability that assigns a detection to a track.
        min_score: detections below this score are ignored.
        class_min_score: per-class floor on top of ``min_score`` (vehicle, pedestrian, cyclist):
            a detection is used iff its score >= max(min_score, its class's floor).
        class_birth_score: per-class floor on top of ``lifecycle.birth_score`` (vehicle,
            pedestrian, cyclist): an unmatched detection starts a track only if its score is also
            >= its class's floor (matching is unchanged: a detection below it can still update
            a track).
        context_radius_m: context search radius around each track's prediction (0: the radius
            the checkpoint was trained with).
        new_track_zero_motion: new tracks start with zero velocity and acceleration (the paper's
            choice); False (default, measured slightly better on our dev split): TSD's state
            from the single detection, which sees the detector's own velocity estimate.
        use_appearance: feed appearance embeddings to the model (False: run as if absent).
        box_smoothing_frames: the written box's size, z and heading axis are averaged over the
            track's last this many detections (1: the last detection's).
        align_speed_mps: above this speed (vehicle, pedestrian, cyclist) the written heading is
            turned by 180 degrees where it points against the estimated velocity.
        threads: torch CPU threads (0: leave torch's setting).
        torchscript: run the network through TorchScript (same results; False: eager mode).
        two_stage: SimpleTrack-style second association stage: tracks left unmatched by the
            first stage (detections with score >= ``high_score``) are matched, on the same TDI
            probabilities, to the detections with ``min_score <= score < high_score``; those
            update tracks but never start one. False: one stage over every detection >=
            ``min_score`` (births still need ``lifecycle.birth_score``).
        high_score: the first stage's lowest detection score (with ``two_stage``).
        score_mode: the written track score (what the evaluator's cutoff sweep ranks):
            ``"detection"`` the matched detection's score; ``"association"`` (default) the TDI association
            probability times the detection's score (a new track: its detection's score). Either
            is multiplied by ``lifecycle.score_decay`` per coasted frame.
        birth_suppress_prob: an unmatched detection that some track's TDI gave at least this
            association probability (it lost in the assignment: a duplicate box of a tracked
            object) starts no track (0: off).
        size_smoothing: 0: the written size is averaged like z (last
            ``box_smoothing_frames`` detections); in (0, 1]: an exponential average of the
            detections' sizes over the track's whole life, this the weight of the newest (as the
            KF's ``smooth_size``).
        size_grow_smoothing: with ``size_smoothing`` > 0, the weight of a detection's size
            component where it is larger than the track's current estimate (0: the same weight
            as ``size_smoothing``). A larger weight lets sizes grow quickly and shrink slowly:
            lidar boxes of partly seen or occluded objects are too small, rarely too large.
        position_smoothing: weight of TSD's position in the written x, y (1: TSD's alone; below
            1 an alpha filter over frames, see :meth:`STTTracker._smooth_positions`).
        motion_smoothing: weight of TSD's velocity and acceleration in the written ones (1: TSD's
            alone; below 1 an exponential average over frames).
        birth_min_dist_m: an unmatched detection closer than this (centre distance, same type) to
            a detection matched this frame starts no track (0: off).
    """

    # Defaults: `sttrack tune --tracker stt --data DEV --segments 6 --rounds 1` on the dev split
    # of the calibrated world (seed 2000, strong profile, the shipped checkpoint; session 6), from
    # the previous defaults (61 trials, objective 0.5397 -> 0.5515: association threshold 0.2 ->
    # 0.05, two association stages, 4 coasted frames written instead of 2, motion smoothing 0.7 ->
    # 1.0); see docs/stt.md "Tuning the tracker settings". Session 7: the per-class birth floor
    # (`--keys class_birth_score` on all 10 dev segments, 0.5502 -> 0.5540: vehicles 0.85).
    lifecycle: LifecycleConfig = LifecycleConfig(birth_score=0.5, min_hits=2, max_age=30,
                                                 max_coast_output=4, score_decay=0.3)
    assoc_threshold: float = 0.05
    min_score: float = 0.1
    class_min_score: tuple[float, float, float] = (0.5, 0.0, 0.0)
    class_birth_score: tuple[float, float, float] = (0.85, 0.0, 0.0)
    context_radius_m: float = 0.0
    new_track_zero_motion: bool = False
    use_appearance: bool = True
    box_smoothing_frames: int = 10
    align_speed_mps: tuple[float, float, float] = (2.0, 1.0, 1.5)
    threads: int = 1
    torchscript: bool = True
    two_stage: bool = True
    high_score: float = 0.7
    score_mode: str = "association"
    birth_suppress_prob: float = 0.2
    birth_min_dist_m: float = 0.0
    size_smoothing: float = 0.05
    size_grow_smoothing: float = 0.8
    position_smoothing: float = 0.5
    motion_smoothing: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.assoc_threshold < 1.0:
            raise ValueError("assoc_threshold must be in (0, 1)")
        if not 0.0 <= self.min_score <= self.high_score <= 1.0:
            raise ValueError("need 0 <= min_score <= high_score <= 1")
        for name in ("class_min_score", "class_birth_score", "align_speed_mps"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"{name} needs 3 values (vehicle, pedestrian, cyclist)")
        if any(not 0.0 <= v <= 1.0 for v in self.class_min_score):
            raise ValueError("class_min_score values must be in [0, 1]")
        if any(not 0.0 <= v <= 1.0 for v in self.class_birth_score):
            raise ValueError("class_birth_score values must be in [0, 1]")
        if self.score_mode not in SCORE_MODES:
            raise ValueError(f"score_mode must be one of {', '.join(SCORE_MODES)}")
        if not 0.0 <= self.size_smoothing <= 1.0 or not 0.0 <= self.size_grow_smoothing <= 1.0:
            raise ValueError("size_smoothing and size_grow_smoothing must be in [0, 1]")
        if not 0.0 < self.position_smoothing <= 1.0 or not 0.0 < self.motion_smoothing <= 1.0:
            raise ValueError("position_smoothing and motion_smoothing must be in (0, 1]")
        if not 0.0 <= self.birth_suppress_prob <= 1.0 or self.birth_min_dist_m < 0:
            raise ValueError("birth_suppress_prob must be in [0, 1] and birth_min_dist_m >= 0")
        if self.context_radius_m < 0 or self.threads < 0 or self.box_smoothing_frames < 1:
            raise ValueError("context_radius_m and threads must be >= 0")


class STTTracker:
    """The ``stt`` tracker (see the module docstring).

    Args:
        model: a trained network, or a checkpoint path.
        config: tracker settings.
        context_radius_m: the checkpoint's training context radius (used when the config's is 0).
    """

    name = "stt"

    def __init__(self, model: STTModel, config: STTConfig | None = None,
                 context_radius_m: float = 6.0) -> None:
        self.config = config or STTConfig()
        if self.config.threads:
            torch.set_num_threads(self.config.threads)
        self.model = model.eval()
        self.inference = inference_module(model, self.config.torchscript)
        mc = model.config
        self.track_length = int(mc.track_length)
        self.context_size = int(mc.context_size)
        self.appearance_dim = int(mc.appearance_dim)
        self.radius = self.config.context_radius_m or context_radius_m
        classes = (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST)
        self._class_floor = np.zeros(max(int(t) for t in ObjectType) + 1)
        self._birth_floor = np.zeros(len(self._class_floor))
        for t, v, b in zip(classes, self.config.class_min_score, self.config.class_birth_score,
                           strict=True):
            self._class_floor[int(t)] = v
            self._birth_floor[int(t)] = b
        # Per-type speed above which the heading is aligned with the velocity (a sign takes the
        # cyclists' value, an unknown type the vehicles', as a sorted lookup of the types gives).
        known = [int(t) for t in classes]
        self._align_mps = np.asarray(self.config.align_speed_mps, np.float64)[np.searchsorted(
            known, np.arange(len(self._class_floor))).clip(0, 2)]
        self.life = Lifecycle(self.config.lifecycle)
        self.reset()

    @classmethod
    def build(cls, config_path: Path | None = None, checkpoint: Path | None = None) -> STTTracker:
        """Registry entry point: ``[stt]`` from ``config_path``, weights from ``checkpoint``.

        Raises:
            InputError: bad config or checkpoint; no shipped checkpoint.
        """
        config = STTConfig()
        if config_path is not None:
            from sttrack.tracking.kalman import load_section

            config = STTConfig.from_dict(load_section(Path(config_path), "stt"),
                                         where=str(config_path))
        path = packaged_checkpoint_path() if checkpoint is None else Path(checkpoint)
        if checkpoint is None and not path.is_file():
            raise InputError("this installation ships no STT checkpoint; pass --checkpoint",
                             path=path)
        model, payload = load_model(path)
        radius = float(payload.get("train_config", {}).get("samples", {}).get(
            "context_radius_m", 6.0))
        return cls(model, config, context_radius_m=radius)

    def reset(self) -> None:
        """Forgets all tracks (call between segments)."""
        t, f = self.track_length, self.appearance_dim
        self.life.reset()
        self.hist_rec = np.zeros((0, t, WORLD_DIM))
        # The frame-free feature columns of each history detection (computed once per detection).
        self.hist_static = np.zeros((0, t, feature_dim(f)), np.float32)
        self.hist_time = np.zeros((0, t))
        self.hist_valid = np.zeros((0, t), bool)
        self.size = np.zeros((0, 3))
        self.pos = np.zeros((0, 2))  # written (smoothed) world x, y at the last frame
        self.motion = np.zeros((0, 4))  # written (smoothed) world vx, vy, ax, ay
        self.state_w = np.zeros((0, 6))
        self.origin = np.zeros((0, 3))
        self.query = torch.zeros(0, self.model.config.d_model)
        self.yaw_ref = np.zeros(0)  # (M,) world yaw of each track's reference frame
        self.tau_s = 0.0
        self.first_micros: int | None = None
        self.last_micros: int | None = None

    def _appearance(self, features: np.ndarray, n: int) -> np.ndarray:
        f = self.appearance_dim
        if f == 0 or not self.config.use_appearance or features.shape[1] == 0:
            return np.full((n, f), np.nan, np.float32)
        if features.shape[1] != f:
            raise InputError(f"detections carry {features.shape[1]}-dim features but the STT "
                             f"checkpoint expects {f}; set use_appearance = false in [stt] to "
                             "run without them", column="features")
        return features.astype(np.float32)

    def _probabilities(self, rec: np.ndarray, static: np.ndarray, types: np.ndarray,
                       usable: np.ndarray, t_now: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """TDI association probabilities, or None where no track has a context.

        Returns:
            (M, N) probabilities (0 outside each track's context) and the (P,) tracks and (P,)
            detections of the context pairs, row-major (by track, then detection).
        """
        m, n = len(self.life), len(rec)
        if m == 0 or n == 0 or not usable.any():
            return None
        dt = t_now - self.tau_s
        s = self.state_w
        pred = s[:, :2] + s[:, 2:4] * dt + 0.5 * s[:, 4:6] * dt * dt
        rows, cols, slot, track, active = _context_pairs(
            pred, rec[:, :2], self.life.types, types, usable, self.radius, self.context_size)
        if len(rows) == 0:
            return None
        feats = pair_frame_features(static, rec, cols, rows, dt, self.origin, self.yaw_ref)
        with torch.inference_mode():
            logits = self.inference.association_logits(
                self.query.index_select(0, torch.from_numpy(active)), torch.from_numpy(feats),
                torch.from_numpy(track), torch.from_numpy(slot), int(slot.max()) + 1)
            prob = torch.sigmoid(logits).numpy().astype(np.float64)
        full = np.zeros((m, n))
        full[rows, cols] = prob
        order = np.lexsort((cols, rows))
        return full, rows[order], cols[order]

    def _associate(self, tdi: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                   types: np.ndarray, scores: np.ndarray,
                   usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hungarian on ``1 - p`` (one or two score stages); matched tracks and detections.

        The context pairs are the only candidates (the cost is inf outside them), so the
        assignment runs on that sparse list (the same pairs as on the dense matrix).
        """
        empty = np.zeros(0, np.int64)
        if tdi is None:
            return empty, empty
        prob, rows, cols = tdi
        c = self.config
        p = prob[rows, cols]
        pairs = (rows, cols, np.where(p > 0.0, 1.0 - p, np.inf))
        m = len(self.life)
        gate = np.full(m, 1.0 - c.assoc_threshold)
        all_tracks = np.ones(m, bool)
        if not c.two_stage:
            return assign_pairs(pairs, self.life.types, types, gate, all_tracks, usable)
        high = usable & (scores >= c.high_score)
        ti, di = assign_pairs(pairs, self.life.types, types, gate, all_tracks, high)
        rest = all_tracks.copy()
        rest[ti] = False
        low = usable & ~high
        if low.any() and rest.any():
            t2, d2 = assign_pairs(pairs, self.life.types, types, gate, rest, low)
            ti, di = np.concatenate([ti, t2]), np.concatenate([di, d2])
        return ti, di

    def _births(self, rec: np.ndarray, types: np.ndarray, scores: np.ndarray,
                usable: np.ndarray, prob: np.ndarray | None, di: np.ndarray) -> np.ndarray:
        """Indices of the unmatched detections that start tracks."""
        c = self.config
        free = usable.copy()
        free[di] = False
        if c.two_stage:
            free &= scores >= c.high_score
        free &= self.life.birth_mask(scores) & (scores >= self._birth_floor[types])
        if prob is not None and c.birth_suppress_prob > 0.0:
            free &= prob.max(axis=0) < c.birth_suppress_prob
        if c.birth_min_dist_m > 0.0 and len(di) and free.any():
            cand = np.flatnonzero(free)
            d = np.hypot(rec[cand, None, 0] - rec[None, di, 0], rec[cand, None, 1] - rec[None, di, 1])
            near = (d < c.birth_min_dist_m) & (types[cand, None] == types[None, di])
            free[cand[near.any(axis=1)]] = False
        return np.flatnonzero(free)

    def _keep(self, mask: np.ndarray) -> None:
        if mask.all():  # most frames: no track died
            return
        for name in ("hist_rec", "hist_static", "hist_time", "hist_valid", "size", "pos",
                     "motion"):
            setattr(self, name, getattr(self, name)[mask])

    def _refresh_queries(self, t_now: float) -> None:
        """DE + TF over every history with query time t; TSD -> states at t (world frame)."""
        m = len(self.life)
        self.tau_s = t_now
        if m == 0:
            self.state_w = np.zeros((0, 6))
            self.origin = np.zeros((0, 3))
            self.yaw_ref = np.zeros(0)
            self.query = self.query[:0]
            return
        t_eff = int(self.hist_valid.sum(axis=1).max())
        valid = self.hist_valid[:, :t_eff]
        feats, dt, self.origin, self.yaw_ref = history_frame_features(
            self.hist_static, self.hist_rec, self.hist_time, self.hist_valid, t_eff, t_now)
        with torch.inference_mode():
            q, state = self.inference(torch.from_numpy(feats), torch.from_numpy(valid),
                                      torch.from_numpy(dt))
            state_ref = state.numpy().astype(np.float64)
        self.query = q
        self.state_w = states_to_world_rows(state_ref, self.origin, self.yaw_ref)
        if self.config.new_track_zero_motion:
            new = self.life.hits == 1
            self.state_w[new, :2] = self.origin[new, :2]
            self.state_w[new, 2:] = 0.0

    def _smooth_positions(self, dt: float) -> None:
        """Sets the written x, y: TSD's position, or an alpha filter of it.

        With ``position_smoothing`` < 1 the previous written position moved by TSD's velocity is
        blended with TSD's new position, which averages the detector's correlated centre errors
        over longer than the T-detection history.
        """
        beta = self.config.position_smoothing
        xy = self.state_w[:, :2]
        if beta >= 1.0 or len(xy) == 0:
            self.pos = xy.copy()
        else:
            pred = self.pos + self.state_w[:, 2:4] * dt  # NaN rows: tracks born this frame
            self.pos = np.where(np.isfinite(self.pos), beta * xy + (1.0 - beta) * pred, xy)
        gamma = self.config.motion_smoothing
        va = self.state_w[:, 2:6]
        if gamma >= 1.0 or len(va) == 0:
            self.motion = va.copy()
        else:
            self.motion = np.where(np.isfinite(self.motion), gamma * va + (1.0 - gamma) * self.motion,
                                   va)

    def _boxes(self, index: np.ndarray) -> np.ndarray:
        """(K, 7) written world boxes of the tracks ``index``.

        x, y come from the state; z, size and heading axis are averaged over the last detections;
        the heading is turned toward the velocity for moving tracks.
        """
        w = min(self.config.box_smoothing_frames, self.track_length)
        boxes = np.empty((len(index), 7))
        boxes[:, :2] = self.pos[index]
        axis = _box_averages(self.hist_rec, self.hist_valid, index, w, boxes)
        if self.config.size_smoothing > 0.0:
            boxes[:, 3:6] = self.size[index]
        heading = self.hist_rec[index, 0, 6]  # the last detection's
        speed = self.state_w[index, 2:4]
        course = np.arctan2(speed[:, 1], speed[:, 0])
        fast = np.hypot(speed[:, 0], speed[:, 1]) > self._align_mps[self.life.types[index]]
        reference = np.where(fast, course, heading)
        boxes[:, 6] = flip_towards(axis, reference)
        return boxes

    def step(self, frame: Frame) -> BoxTable:
        """Consumes one frame and returns its confirmed tracks (vehicle frame).

        Args:
            frame: the next frame of the segment.

        Returns:
            TRACKS-kind table of the frame's confirmed tracks.
        """
        check_frame_order(self.last_micros, frame)
        if self.first_micros is None:
            self.first_micros = frame.timestamp_micros
        self.last_micros = frame.timestamp_micros
        t_now = (frame.timestamp_micros - self.first_micros) * 1e-6
        det = detections_in_world(frame)
        n = len(det)
        rec = world_records(det.boxes, det.speed, det.accel, det.types, det.scores)
        static = frame_free_rows(rec, self._appearance(det.features, n))
        usable = det.scores >= np.maximum(self.config.min_score, self._class_floor[det.types])

        tdi = self._probabilities(rec, static, det.types, usable, t_now)
        prob = None if tdi is None else tdi[0]
        ti, di = self._associate(tdi, det.types, det.scores, usable)
        new = self._births(rec, det.types, det.scores, usable, prob, di)
        track_scores = det.scores[di]
        if self.config.score_mode == "association" and prob is not None:
            track_scores = track_scores * prob[ti, di]
        self.life.update(ti, track_scores)
        if len(ti):
            _append_detections(self.hist_rec, self.hist_static, self.hist_time, self.hist_valid,
                               self.size, ti, di, rec, static, t_now, self.config.size_smoothing,
                               self.config.size_grow_smoothing)
        keep = self.life.compact()
        self._keep(keep)

        if len(new):
            self.life.birth(det.types[new], det.scores[new])
            b, t = len(new), self.track_length
            hist_rec = np.zeros((b, t, WORLD_DIM))
            hist_rec[:, 0] = rec[new]
            hist_static = np.zeros((b, t, static.shape[1]), np.float32)
            hist_static[:, 0] = static[new]
            hist_time = np.zeros((b, t))
            hist_time[:, 0] = t_now
            hist_valid = np.zeros((b, t), bool)
            hist_valid[:, 0] = True
            self.hist_rec = np.concatenate([self.hist_rec, hist_rec])
            self.hist_static = np.concatenate([self.hist_static, hist_static])
            self.hist_time = np.concatenate([self.hist_time, hist_time])
            self.hist_valid = np.concatenate([self.hist_valid, hist_valid])
            self.size = np.concatenate([self.size, rec[new, 3:6]])
            self.pos = np.concatenate([self.pos, np.full((b, 2), np.nan)])
            self.motion = np.concatenate([self.motion, np.full((b, 4), np.nan)])

        t_prev = self.tau_s  # every live track's position was written at the previous frame
        self._refresh_queries(t_now)
        self._smooth_positions(t_now - t_prev)
        out = np.flatnonzero(self.life.output_mask())
        boxes = self._boxes(out)
        return tracks_table(frame, self.life.id_strings(out), self.life.types[out], boxes,
                            self.life.scores[out], self.motion[out, :2], self.motion[out, 2:])
