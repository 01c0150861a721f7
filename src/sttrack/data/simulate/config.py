"""Configuration of the simulator: the world (:class:`SimConfig`) and the detector (:class:`DetectorProfile`).

Every number of a detector profile lives in one file, ``sttrack/configs/detector_profiles.toml``
(sections ``[strong]`` and ``[weak]``), so that calibrating a profile is a change of numbers only.
Per-class values are tuples ordered (vehicle, pedestrian, cyclist), see :data:`CLASS_TYPES`.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from importlib import resources
from typing import Any

from sttrack.errors import InputError
from sttrack.types import FrozenConfig, ObjectType

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

CLASS_TYPES: tuple[ObjectType, ObjectType, ObjectType] = (
    ObjectType.VEHICLE,
    ObjectType.PEDESTRIAN,
    ObjectType.CYCLIST,
)
"""Order of the per-class tuples of :class:`DetectorProfile` (class index 0, 1, 2)."""

PROFILE_NAMES: tuple[str, ...] = ("strong", "weak")

F3 = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class DetectorProfile(FrozenConfig):
    """Noise levels and probabilities of one simulated detector (DESIGN §6).

    Get the shipped profiles with :meth:`named`; the meaning of every field is documented next to
    its value in ``sttrack/configs/detector_profiles.toml``. Per-class tuples are ordered
    (vehicle, pedestrian, cyclist).
    """

    detect_p_max: F3
    detect_points_50: F3
    detect_points_width: float
    miss_latent_sigma: float
    miss_corr_frames: float
    center_bias_sigma_m: F3
    center_white_sigma_m: F3
    bias_corr_frames: float
    longitudinal_factor: F3
    error_range_scale_m: float
    error_points_ref: float
    occlusion_bias_frac: float
    occlusion_lateral_gain: float
    occlusion_shrink_frac: float
    partial_start_prob: F3
    partial_points_ref: float
    partial_mean_frames: float
    partial_frac_sigma: F3
    gait_amplitude_m: float
    gait_hz_per_mps: float
    size_bias_sigma_frac: F3
    size_white_sigma_frac: F3
    heading_bias_sigma_rad: F3
    heading_white_sigma_rad: F3
    flip_start_prob: F3
    flip_points_ref: float
    flip_mean_frames: float
    score_bias: F3
    score_iou_gain: float
    score_points_gain: float
    score_sigma: float
    clutter_per_frame: float
    clutter_type_probs: F3
    clutter_score_beta: tuple[float, float]
    ghost_births_per_frame: float
    ghost_life_frames: tuple[int, int]
    ghost_detect_prob: float
    ghost_score_range: tuple[float, float]
    ghost_type_probs: F3
    split_min_length_m: float
    split_start_prob: float
    split_mean_frames: float
    duplicate_prob: F3
    cyclist_as_pedestrian_prob: float
    feature_dim: int
    feature_sigma: float
    feature_occlusion_sigma: float
    feature_range_sigma: float
    velocity_sigma_static_mps: float
    velocity_sigma_moving_mps: float
    velocity_sigma_per_speed: float
    accel_sigma_static_mps2: float
    accel_sigma_moving_mps2: float
    accel_gain: float
    motion_corr_frames: float
    static_speed_mps: float

    def __post_init__(self) -> None:
        probs = ("detect_p_max", "flip_start_prob", "partial_start_prob", "clutter_type_probs",
                 "ghost_type_probs", "duplicate_prob")
        for name in probs:
            values = getattr(self, name)
            if any(not 0.0 <= v <= 1.0 for v in values):
                raise ValueError(f"{name} must lie in [0, 1], got {values}")
        for name in ("ghost_detect_prob", "split_start_prob", "cyclist_as_pedestrian_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if any(v < 0 for v in values):
                raise ValueError(f"{f.name} must be non-negative, got {value}")
        for name in ("miss_corr_frames", "bias_corr_frames", "flip_mean_frames",
                     "split_mean_frames", "partial_mean_frames", "motion_corr_frames", "error_range_scale_m",
                     "detect_points_width"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive")
        if self.ghost_life_frames[0] < 1 or self.ghost_life_frames[1] < self.ghost_life_frames[0]:
            raise ValueError("ghost_life_frames must be [min >= 1, max >= min]")

    @classmethod
    def named(cls, name: str) -> DetectorProfile:
        """One of the shipped profiles (``"strong"`` or ``"weak"``).

        Raises:
            InputError: for an unknown name.
        """
        data = _profile_table()
        if name not in data:
            raise InputError(f"unknown detector profile {name!r}; choose one of "
                             f"{', '.join(sorted(data))}")
        return cls.from_dict(dict(data[name]), where=f"detector_profiles.toml[{name}]")


@functools.lru_cache(maxsize=1)
def _profile_table() -> dict[str, dict[str, Any]]:
    text = resources.files("sttrack").joinpath("configs/detector_profiles.toml").read_text()
    return tomllib.loads(text)


# --- label model (issue 11 item 5; owned with sttrack.data.simulate.labels) ---------------------


@dataclasses.dataclass(frozen=True)
class LabelModel(FrozenConfig):
    """Annotation error and motion smoothing of the simulated labels (DESIGN §6).

    See :mod:`sttrack.data.simulate.labels` for the model. In a TOML file these are the fields of
    a ``[labels]`` table.

    Attributes:
        center_sigma_m: standard deviation of the smooth centre error, per world axis.
        heading_sigma_rad: standard deviation of the smooth heading error.
        size_sigma_frac: relative standard deviation of the per-track size error (per dimension).
        error_corr_s: standard deviation of the Gaussian kernel that smooths the errors in time.
        speed_window_s: half-width of the local quadratic fit that gives the labelled velocity.
        accel_window_s: half-width of the local quadratic fit that gives the labelled acceleration.
    """

    center_sigma_m: float = 0.03
    heading_sigma_rad: float = 0.01
    size_sigma_frac: float = 0.01
    error_corr_s: float = 1.0
    speed_window_s: float = 0.3
    accel_window_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("center_sigma_m", "heading_sigma_rad", "size_sigma_frac"):
            value = getattr(self, name)
            if not 0.0 <= value <= 0.2:
                raise ValueError(f"labels.{name} must lie in [0, 0.2], got {value}")
        for name in ("error_corr_s", "speed_window_s", "accel_window_s"):
            value = getattr(self, name)
            if not 0.0 < value <= 10.0:
                raise ValueError(f"labels.{name} must lie in (0, 10] seconds, got {value}")


# --- end of the label model ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SimConfig(FrozenConfig):
    r"""The simulated world: road map, traffic, pedestrians, sensor, and the detector profile.

    Ranges ``(lo, hi)`` are sampled uniformly per segment or per agent. In a TOML file,
    ``detector`` is either a profile name (``detector = "weak"``) or a table of overrides with an
    optional ``base`` profile (``[detector]\\nbase = "strong"\\nclutter_per_frame = 3.0``).

    Attributes:
        frames: frames per segment (10 Hz by default, like WOD).
        dt_s: time between frames.
        range_m: labels hold objects within this BEV distance of the ego.
        lane_width_m: width of a driving lane.
        lanes_main: driving lanes per direction on the ego's road.
        lanes_cross_choices: driving lanes per direction of the crossing road (one is drawn).
        parking_width_m: width of the parking lanes along both curbs.
        sidewalk_width_m: width of the sidewalks beyond the parking lanes.
        parking_occupancy: fraction of parking spots taken (drawn per segment).
        parking_lot_prob: probability of a parking lot beside each road side near the ego.
        moving_spacing_m: mean distance between moving vehicles of a lane (drawn per segment).
        turn_probs: (right, left) turn probabilities of vehicles reaching the intersection.
        lane_change_prob: probability that a straight-driving vehicle changes lane once.
        pullouts: number of parked vehicles that pull out during the segment (drawn range).
        long_vehicle_prob: fraction of trucks and buses among vehicles.
        vehicle_speed_mps: desired speeds of lane-following vehicles.
        ego_speed_mps: desired speed of the ego.
        ego_start_before_m: distance of the ego before the intersection at the first frame
            (negative: past it), before the burn-in motion.
        ego_turn_prob: probability that the ego turns at the intersection.
        ego_lane_change_prob: probability that the ego changes lanes after the junction.
        ego_green_arrival_prob: probability that the ego reaches the junction in a green phase
            at the head of its platoon (otherwise its start is random: it may wait at red).
        ego_parked_prob: probability that the ego starts parked at a curb (it may pull out).
        ego_slow_prob: probability that the ego drives slowly (``ego_slow_speed_mps``).
        ego_slow_speed_mps: desired speed of a slow ego.
        t_junction_prob: probability that the junction is a T (three legs) instead of four legs.
        leg_angle_jitter_deg: random deviation of the legs' directions from a regular junction.
        road_bend_prob: probability of a bend at each vertex of a leg's centre polyline.
        road_bend_deg: heading change of a bend (drawn range, either sign).
        road_bend_spacing_m: distance between the vertices of a leg's centre polyline.
        turn_radius_m: (min, max) radius of the tightest point of a junction turn; turns the
            geometry cannot fit in the range are not driven.
        turn_lateral_accel_mps2: lateral acceleration drivers accept in curves (drawn per
            vehicle; the curve speed limit is ``sqrt(a_lat R)``).
        cyclist_speed_mps: desired speeds of cyclists.
        pedestrians_per_100m: pedestrians per 100 m of sidewalk (drawn per segment).
        standing_frac: fraction of pedestrians that stand still.
        crossing_frac: fraction of walking pedestrians that cross at a crosswalk.
        jaywalk_frac: fraction of walking pedestrians that cross mid-block.
        group_prob: probability that a pedestrian walks in a group of 2.
        pedestrian_accel_mps2: acceleration and braking of walking pedestrians (drawn range).
        pedestrian_speed_factor: a walker's preferred speed changes every ~2 s by a factor
            drawn from this range.
        cyclists: number of cyclists (drawn range).
        green_s: green duration of each road's signal phase (drawn range).
        yellow_s: yellow duration.
        all_red_s: all-red clearance.
        sensor_height_m: lidar height above ground (occlusion shadows).
        points_coef: lidar point density: points = coef * angular width * height * visibility / range.
        occlusion_bins: angular bins of the BEV occlusion raster.
        timestamp_base_micros: timestamp of the first frame of every segment.
        detector: the detector profile.
        labels: the label model (annotation error, derived motion).
    """

    frames: int = 200
    dt_s: float = 0.1
    range_m: float = 75.0
    lane_width_m: float = 3.5
    lanes_main: int = 2
    lanes_cross_choices: tuple[int, ...] = (1, 2)
    parking_width_m: float = 2.5
    sidewalk_width_m: float = 4.0
    parking_occupancy: tuple[float, float] = (0.25, 0.65)
    parking_lot_prob: float = 0.2
    moving_spacing_m: tuple[float, float] = (16.0, 38.0)
    turn_probs: tuple[float, float] = (0.3, 0.3)
    lane_change_prob: float = 0.12
    pullouts: tuple[int, int] = (1, 3)
    long_vehicle_prob: float = 0.06
    vehicle_speed_mps: tuple[float, float] = (10.0, 15.5)
    ego_speed_mps: tuple[float, float] = (9.0, 14.0)
    ego_start_before_m: tuple[float, float] = (-80.0, 100.0)
    ego_turn_prob: float = 0.6
    ego_lane_change_prob: float = 0.3
    ego_green_arrival_prob: float = 0.8
    ego_parked_prob: float = 0.05
    ego_slow_prob: float = 0.1
    ego_slow_speed_mps: tuple[float, float] = (2.0, 5.0)
    t_junction_prob: float = 0.35
    leg_angle_jitter_deg: float = 25.0
    road_bend_prob: float = 0.7
    road_bend_deg: tuple[float, float] = (20.0, 55.0)
    road_bend_spacing_m: tuple[float, float] = (35.0, 90.0)
    turn_radius_m: tuple[float, float] = (6.0, 25.0)
    turn_lateral_accel_mps2: tuple[float, float] = (1.8, 2.8)
    cyclist_speed_mps: tuple[float, float] = (3.5, 7.0)
    pedestrians_per_100m: tuple[float, float] = (3.0, 6.5)
    standing_frac: float = 0.35
    crossing_frac: float = 0.3
    jaywalk_frac: float = 0.04
    group_prob: float = 0.25
    pedestrian_accel_mps2: tuple[float, float] = (0.5, 1.5)
    pedestrian_speed_factor: tuple[float, float] = (0.6, 1.3)
    cyclists: tuple[int, int] = (6, 14)
    green_s: tuple[float, float] = (10.0, 20.0)
    yellow_s: float = 3.0
    all_red_s: float = 4.0
    sensor_height_m: float = 2.2
    points_coef: float = 80000.0
    occlusion_bins: int = 1440
    timestamp_base_micros: int = 1_600_000_000_000_000
    detector: DetectorProfile = dataclasses.field(
        default_factory=lambda: DetectorProfile.named("strong"))
    labels: LabelModel = dataclasses.field(default_factory=LabelModel)

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if self.dt_s <= 0 or self.range_m <= 0 or self.lane_width_m <= 0:
            raise ValueError("dt_s, range_m and lane_width_m must be positive")
        if self.lanes_main < 1 or not self.lanes_cross_choices or min(self.lanes_cross_choices) < 1:
            raise ValueError("roads need at least one lane per direction")
        for name in ("parking_occupancy", "moving_spacing_m", "pullouts", "vehicle_speed_mps",
                     "ego_speed_mps", "pedestrians_per_100m", "cyclists",
                     "green_s", "ego_slow_speed_mps", "road_bend_deg", "pedestrian_speed_factor"):
            lo, hi = getattr(self, name)
            if lo > hi or lo < 0:
                raise InputError(f"{name} must be a range (lo <= hi, lo >= 0), got {(lo, hi)}",
                                 column=name)
        for name in ("turn_radius_m", "turn_lateral_accel_mps2", "cyclist_speed_mps",
                     "pedestrian_accel_mps2", "road_bend_spacing_m"):
            lo, hi = getattr(self, name)
            if lo > hi or lo <= 0:
                raise InputError(f"{name} must be a range of positive values (0 < lo <= hi), "
                                 f"got {(lo, hi)}", column=name)
        for name in ("parking_lot_prob", "lane_change_prob", "long_vehicle_prob", "ego_turn_prob",
                     "standing_frac", "crossing_frac", "jaywalk_frac", "group_prob",
                     "ego_lane_change_prob", "ego_parked_prob", "ego_slow_prob",
                     "ego_green_arrival_prob",
                     "t_junction_prob", "road_bend_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"{name} must lie in [0, 1], got {getattr(self, name)}",
                                 column=name)
        if self.ego_parked_prob + self.ego_slow_prob > 1.0:
            raise InputError("ego_parked_prob + ego_slow_prob must be <= 1", column="ego_slow_prob")
        if not 0.0 <= self.leg_angle_jitter_deg <= 30.0:
            raise InputError("leg_angle_jitter_deg must lie in [0, 30] (legs must stay >= 45 "
                             f"degrees apart), got {self.leg_angle_jitter_deg}",
                             column="leg_angle_jitter_deg")
        if self.road_bend_deg[1] > 60.0:
            raise InputError(f"road_bend_deg must stay <= 60 degrees, got {self.road_bend_deg}",
                             column="road_bend_deg")
        if self.road_bend_spacing_m[0] < 30.0:
            raise InputError("road_bend_spacing_m must be >= 30 m (a bend needs room), got "
                             f"{self.road_bend_spacing_m}", column="road_bend_spacing_m")
        if self.turn_radius_m[0] > 15.0:
            raise InputError("turn_radius_m's minimum must be <= 15 m, or no right turn fits the "
                             f"junction (no drivable route), got {self.turn_radius_m}",
                             column="turn_radius_m")
        if self.pedestrian_speed_factor[1] > 2.0 or self.pedestrian_speed_factor[0] <= 0.0:
            raise InputError("pedestrian_speed_factor must lie in (0, 2], got "
                             f"{self.pedestrian_speed_factor}", column="pedestrian_speed_factor")
        if self.ego_start_before_m[0] > self.ego_start_before_m[1]:
            raise ValueError("ego_start_before_m must be a range (lo <= hi)")
        if sum(self.turn_probs) > 1 or min(self.turn_probs) < 0:
            raise ValueError("turn_probs must be non-negative with sum <= 1")
        if self.moving_spacing_m[0] < 8.0:
            raise ValueError("moving_spacing_m must be >= 8 m")
        if self.occlusion_bins < 16:
            raise ValueError("occlusion_bins must be >= 16")

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> SimConfig:
        """Like :meth:`FrozenConfig.from_dict`, accepting a profile name or overrides for ``detector``."""
        data = dict(data)
        det = data.pop("detector", None)
        config = super().from_dict(data, where=where)
        if det is None:
            return config
        if isinstance(det, str):
            profile = DetectorProfile.named(det)
        elif isinstance(det, dict):
            det = dict(det)
            base = DetectorProfile.named(str(det.pop("base", "strong")))
            merged = {**base.to_dict(), **det}
            profile = DetectorProfile.from_dict(merged, where=f"{where}.detector")
        else:
            raise InputError("detector must be a profile name or a table", path=where,
                             column="detector")
        return config.replace(detector=profile)

    @classmethod
    def for_profile(cls, detector: str = "strong", **changes: Any) -> SimConfig:
        """The default world with a named detector profile and optional field changes."""
        return cls(detector=DetectorProfile.named(detector), **changes)
