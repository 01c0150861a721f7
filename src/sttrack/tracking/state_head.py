"""The detector state-head baseline (``state-head``): the paper's SWFormer+SH (§IV, Table II).

Association, box filtering and life cycle are exactly those of the ``kf`` tracker
(:class:`~sttrack.tracking.kalman.KalmanTracker`, config section ``[state-head]`` with the same
keys as ``[kf]``), so both baselines produce the same tracks and the same MOTA on the same
detections; only the reported motion differs: each track writes the velocity and acceleration
that the detector itself estimated for the detection last associated with it (a null estimate
counts as 0), rotated into the frame's vehicle axes. A coasting track keeps its last detection's
estimates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sttrack.tracking.base import WorldDetections
from sttrack.tracking.kalman import KalmanConfig, KalmanTracker, load_section, packaged_config_path
from sttrack.types import FloatArray


class StateHeadTracker(KalmanTracker):
    """The ``state-head`` tracker (see the module docstring)."""

    name = "state-head"

    @classmethod
    def build(cls, config_path: Path | None = None,
              checkpoint: Path | None = None) -> StateHeadTracker:
        """Registry entry point: loads ``[state-head]`` from ``config_path`` (default: shipped)."""
        del checkpoint
        where = str(config_path or packaged_config_path())
        return cls(KalmanConfig.from_dict(load_section(config_path, "state-head"), where=where))

    def reset(self) -> None:
        """Forgets all tracks."""
        super().reset()
        self.det_speed = np.zeros((0, 2))
        self.det_accel = np.zeros((0, 2))

    @staticmethod
    def _motion_of(det: WorldDetections, di: np.ndarray) -> tuple[FloatArray, FloatArray]:
        return np.nan_to_num(det.speed[di], nan=0.0), np.nan_to_num(det.accel[di], nan=0.0)

    def _update(self, ti: np.ndarray, det: WorldDetections, di: np.ndarray) -> None:
        super()._update(ti, det, di)
        self.det_speed[ti], self.det_accel[ti] = self._motion_of(det, di)

    def _compact(self) -> np.ndarray:
        keep = super()._compact()
        self.det_speed, self.det_accel = self.det_speed[keep], self.det_accel[keep]
        return keep

    def _birth(self, det: WorldDetections, di: np.ndarray) -> np.ndarray:
        di = super()._birth(det, di)
        speed, accel = self._motion_of(det, di)
        self.det_speed = np.concatenate([self.det_speed, speed])
        self.det_accel = np.concatenate([self.det_accel, accel])
        return di

    def _output_motion(self) -> tuple[FloatArray, FloatArray]:
        return self.det_speed, self.det_accel
