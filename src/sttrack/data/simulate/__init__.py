"""The simulated WOD-like driving benchmark (DESIGN §6): world, traffic, lidar visibility, detector.

Public interface: :class:`SimConfig`, :class:`DetectorProfile` (``DetectorProfile.named("strong")``),
:func:`simulate_segment` and :func:`simulate_dataset`.
"""

from sttrack.data.simulate.config import CLASS_TYPES, PROFILE_NAMES, DetectorProfile, SimConfig
from sttrack.data.simulate.core import scene_seed, segment_name, simulate_dataset, simulate_segment

__all__ = [
    "CLASS_TYPES",
    "PROFILE_NAMES",
    "DetectorProfile",
    "SimConfig",
    "scene_seed",
    "segment_name",
    "simulate_dataset",
    "simulate_segment",
]
