"""The evaluation thresholds of DESIGN §5, in one frozen config."""

from __future__ import annotations

import dataclasses

from sttrack.types import TRACKED_TYPES, FrozenConfig, ObjectType


def _per_class(vehicle: float, vru: float) -> dict[str, float]:
    return {"vehicle": vehicle, "pedestrian": vru, "cyclist": vru}


def _default_cutoffs() -> tuple[float, ...]:
    return tuple(round(i / 100, 2) for i in range(101))


CLASS_KEYS: tuple[str, ...] = tuple(t.key for t in TRACKED_TYPES)
"""The evaluated classes, in output order: vehicle, pedestrian, cyclist."""


@dataclasses.dataclass(frozen=True)
class EvalConfig(FrozenConfig):
    """Thresholds of the tracking evaluation (DESIGN §5); keys of the dicts are class names.

    Attributes:
        iou_threshold: a pair can match iff 3D IoU ≥ this (vehicle 0.7, pedestrian/cyclist 0.5).
            Also the IoU threshold of IDF1.
        velocity_threshold_mps: S-MOTA's t_v: matching also needs ‖v_pred − v_gt‖ < t_v.
        accel_threshold_mps2: S-MOTA's t_a: matching also needs ‖a_pred − a_gt‖ < t_a.
        static_speed_mps: MOTP_S speed bins: static if ‖v_gt‖ < this.
        fast_speed_mps: ... slow if below this, fast at or above it.
        large_error_position_m: MOTP_S ``num_large_errors`` counts position errors > this.
        large_error_velocity_mps: ... velocity errors > this.
        large_error_accel_mps2: ... acceleration errors > this.
        score_cutoffs: the swept score cutoffs; a pred is used at cutoff c iff score ≥ c.
        range_bins_m: lower edges of the range breakdown (BEV distance from the ego origin);
            the last bin is open-ended: (0, 30, 50) gives 0–30, 30–50, 50+ m.
        hota_alphas: the localisation thresholds HOTA averages over (TrackEval's 0.05..0.95).
    """

    iou_threshold: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(0.7, 0.5))
    velocity_threshold_mps: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(1.0, 0.5))
    accel_threshold_mps2: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(1.0, 0.5))
    static_speed_mps: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(0.5, 0.2))
    fast_speed_mps: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(5.0, 1.5))
    large_error_position_m: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(1.0, 0.5))
    large_error_velocity_mps: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(1.0, 0.5))
    large_error_accel_mps2: dict[str, float] = dataclasses.field(
        default_factory=lambda: _per_class(1.0, 0.5))
    score_cutoffs: tuple[float, ...] = dataclasses.field(default_factory=_default_cutoffs)
    range_bins_m: tuple[float, ...] = (0.0, 30.0, 50.0)
    hota_alphas: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(1, 20))

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, dict):
                missing = sorted(set(CLASS_KEYS) - set(value))
                unknown = sorted(set(value) - set(CLASS_KEYS))
                if missing or unknown:
                    raise ValueError(f"{f.name} needs exactly the keys {', '.join(CLASS_KEYS)}"
                                     f" (missing {missing}, unknown {unknown})")
                if any(float(v) < 0 for v in value.values()):
                    raise ValueError(f"{f.name} must be non-negative")
        cut = self.score_cutoffs
        if not cut or any(b <= a for a, b in zip(cut, cut[1:], strict=False)):
            raise ValueError("score_cutoffs must be non-empty and strictly increasing")
        rb = self.range_bins_m
        if not rb or rb[0] != 0.0 or any(b <= a for a, b in zip(rb, rb[1:], strict=False)):
            raise ValueError("range_bins_m must start at 0 and strictly increase")
        for name, value in self.iou_threshold.items():
            if not 0.0 < value <= 1.0:
                raise ValueError(f"iou_threshold[{name}] must be in (0, 1]")

    def for_type(self, field: str, object_type: ObjectType) -> float:
        """One per-class threshold, e.g. ``for_type("iou_threshold", ObjectType.VEHICLE)``."""
        return float(getattr(self, field)[object_type.key])

    def range_bin_names(self) -> list[str]:
        """Names of the range bins: ``["0-30", "30-50", "50+"]``."""
        edges = [f"{e:g}" for e in self.range_bins_m]
        return [f"{a}-{b}" for a, b in zip(edges, edges[1:], strict=False)] + [f"{edges[-1]}+"]
