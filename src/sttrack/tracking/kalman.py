"""The tuned Kalman-filter tracker (``kf``): the paper's KF baseline (§IV), vectorised over tracks.

Tracking runs in the world frame (:mod:`sttrack.tracking.base`), so the motion model sees
ground-relative motion only. Every per-track quantity is a row of an array; ``step`` has no
Python loop over tracks or detections.

**Ground-plane motion** (selectable, ``motion_model``), with ``dt`` from the frames' timestamps:

- ``ca`` (default) — constant acceleration, state ``s = [x, y, vx, vy, ax, ay]``,
  ``x' = x + vx dt + ax dt²/2``, ``vx' = vx + ax dt``; white jerk of spectral density ``q``
  (m²/s⁵), i.e. per axis ``Q = q [[dt⁵/20, dt⁴/8, dt³/6], [dt⁴/8, dt³/3, dt²/2], [dt³/6, dt²/2, dt]]``.
- ``cv`` — constant velocity, the same state with the acceleration pinned to 0; white
  acceleration of density ``q`` (m²/s³), ``Q = q [[dt³/3, dt²/2], [dt²/2, dt]]``.
- ``ctra`` — constant turn rate and acceleration, extended KF on ``[x, y, θ, v, ω, a]``
  (θ the direction of motion), midpoint integration
  ``x' = x + (v dt + a dt²/2) cos(θ + ω dt/2)``; white jerk ``q`` on ``(v, a)`` and white yaw
  acceleration ``q_yaw`` on ``(θ, ω)``. The box heading is measured as θ (180°-flip corrected).
  Velocity and acceleration are written as ``v (cos θ, sin θ)`` and
  ``a (cos θ, sin θ) + v ω (-sin θ, cos θ)``.

The measurement is the detection centre (and for ``ctra`` its heading) with per-class noise
``r_pos`` (m) / ``r_yaw`` (rad). New tracks start at the detection with zero velocity and
acceleration (paper §III-D). ``z``, the box size and the box heading are smoothed separately
(exponential averages; the heading after 180° flip correction: a detection heading more than 90°
from the track's is turned by 180° before averaging; once a track moves faster than
``align_speed`` its box heading is aligned with its velocity).

**Association** (SimpleTrack): stage 1 matches detections with score ≥ ``high_score`` to every
track, by 3D GIoU (cost ``1 - GIoU``, admissible iff ``GIoU ≥ giou_min``, candidates prefiltered
by centre distance ``max_dist``) or by squared Mahalanobis distance of the centre
(admissible iff ``d² ≤ mahalanobis_max``), per class; stage 2 matches the remaining tracks to
detections with ``low_score ≤ score < high_score``. Only stage-1 detections start tracks.
All per-class numbers live in TOML (``src/sttrack/configs/kf.toml``, section ``[kf]``).
"""

from __future__ import annotations

import dataclasses
import enum
from importlib import resources
from pathlib import Path
from typing import Any

import numba
import numpy as np

from sttrack.data.io import BoxTable, Frame
from sttrack.errors import InputError
from sttrack.geometry.transforms import wrap_angle
from sttrack.tracking.association import assign_pairs, giou_pairs, mahalanobis_cost
from sttrack.tracking.base import WorldDetections, check_frame_order, detections_in_world, tracks_table
from sttrack.tracking.lifecycle import Lifecycle, LifecycleConfig
from sttrack.types import FloatArray, FrozenConfig, ObjectType, load_toml


class MotionModel(enum.Enum):
    """Ground-plane motion model of the KF."""

    CA = "ca"
    CV = "cv"
    CTRA = "ctra"


class AssociationMetric(enum.Enum):
    """Track-detection affinity used by the KF's association."""

    GIOU = "giou"
    MAHALANOBIS = "mahalanobis"


@dataclasses.dataclass(frozen=True)
class ClassParams(FrozenConfig):
    """Per-class filter and association numbers.

    Attributes:
        q: spectral density of the white noise driving the motion model (jerk for ``ca`` and
            ``ctra``, m²/s⁵; acceleration for ``cv``, m²/s³).
        q_yaw: spectral density of the yaw acceleration (``ctra``), rad²/s³.
        r_pos: std of a detection centre, m.
        r_yaw: std of a detection heading (``ctra``), rad.
        p0_vel: initial velocity std, m/s.
        p0_acc: initial acceleration std, m/s².
        p0_omega: initial turn-rate std (``ctra``), rad/s.
        giou_min: minimum 3D GIoU of an admissible pair.
        max_dist: centre-distance prefilter for GIoU, m.
        mahalanobis_max: maximum squared Mahalanobis distance of an admissible pair.
        smooth_size: weight of a new detection in the z and size averages.
        smooth_yaw: weight of a new detection in the box-heading average.
        align_speed: above this speed (m/s) the box heading follows the velocity direction.
    """

    q: float = 1.0
    q_yaw: float = 0.1
    r_pos: float = 0.3
    r_yaw: float = 0.3
    p0_vel: float = 10.0
    p0_acc: float = 3.0
    p0_omega: float = 0.5
    giou_min: float = -0.5
    max_dist: float = 6.0
    mahalanobis_max: float = 11.0
    smooth_size: float = 0.3
    smooth_yaw: float = 0.5
    align_speed: float = 3.0

    def __post_init__(self) -> None:
        for name in ("q", "q_yaw", "r_pos", "r_yaw", "p0_vel", "p0_acc", "p0_omega", "max_dist"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        for name in ("smooth_size", "smooth_yaw"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1]")


@dataclasses.dataclass(frozen=True)
class KalmanConfig(FrozenConfig):
    """Configuration of the ``kf`` tracker (TOML section ``[kf]``).

    Attributes:
        motion_model: ``ca``, ``cv`` or ``ctra``.
        association: ``giou`` or ``mahalanobis``.
        high_score: detections at or above it take part in stage 1 (and may start tracks).
        low_score: detections below it are ignored; ``[low, high)`` go to stage 2.
        two_stage: whether stage 2 runs.
        lifecycle: birth, confirmation and death rules.
        vehicle: vehicle numbers.
        pedestrian: pedestrian numbers.
        cyclist: cyclist numbers.
    """

    motion_model: MotionModel = MotionModel.CA
    association: AssociationMetric = AssociationMetric.GIOU
    high_score: float = 0.5
    low_score: float = 0.1
    two_stage: bool = True
    lifecycle: LifecycleConfig = dataclasses.field(default_factory=LifecycleConfig)
    vehicle: ClassParams = dataclasses.field(default_factory=ClassParams)
    pedestrian: ClassParams = dataclasses.field(
        default_factory=lambda: ClassParams(q=2.0, r_pos=0.15, p0_vel=2.0, p0_acc=1.0,
                                            max_dist=3.0, giou_min=-0.7, align_speed=1e3))
    cyclist: ClassParams = dataclasses.field(
        default_factory=lambda: ClassParams(q=2.0, r_pos=0.2, p0_vel=5.0, p0_acc=2.0,
                                            max_dist=4.0, giou_min=-0.7))

    def __post_init__(self) -> None:
        if not 0.0 <= self.low_score <= self.high_score <= 1.0:
            raise ValueError("need 0 <= low_score <= high_score <= 1")

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> KalmanConfig:
        """:meth:`FrozenConfig.from_dict`, with each class table on its class's defaults.

        A class table that leaves keys out gets that class's defaults (``[kf.pedestrian] q =
        3.0`` keeps the pedestrian ``r_pos``, ``max_dist`` and ``align_speed``), not the generic
        :class:`ClassParams` ones.
        """
        data = dict(data)
        defaults = cls()
        for name in _CLASS_KEYS:
            if isinstance(data.get(name), dict):
                data[name] = {**getattr(defaults, name).to_dict(), **data[name]}
        return super().from_dict(data, where)


def packaged_config_path() -> Path:
    """The shipped, tuned config file (``sttrack/configs/kf.toml``)."""
    return Path(str(resources.files("sttrack") / "configs" / "kf.toml"))


def load_section(path: Path | None, section: str) -> dict[str, Any]:
    """Reads one tracker's table from a TOML file (``[section]``, or the whole file if absent).

    Args:
        path: the file (default: the shipped ``kf.toml``).
        section: table name, e.g. ``kf`` or ``state-head``.

    Returns:
        The table as a dict.
    """
    path = packaged_config_path() if path is None else Path(path)
    data = load_toml(path)
    if section in data and isinstance(data[section], dict):
        return data[section]  # type: ignore[no-any-return]
    others = {"kf", "state-head", "stt"} & set(data)
    if others:
        raise InputError(f"config has no [{section}] table (it has {sorted(others)})", path=path)
    return data


_CLASS_KEYS = ("vehicle", "pedestrian", "cyclist")


def class_table(config: Any, field: str) -> FloatArray:
    """Per-type lookup of one per-class number (types 0..4; unknown / sign get vehicle's).

    Args:
        config: a config with ``vehicle``, ``pedestrian``, ``cyclist`` :class:`ClassParams`.
        field: the :class:`ClassParams` field.

    Returns:
        (5,) values indexed by :class:`~sttrack.types.ObjectType`.
    """
    out = np.full(5, getattr(config.vehicle, field), np.float64)
    out[ObjectType.PEDESTRIAN] = getattr(config.pedestrian, field)
    out[ObjectType.CYCLIST] = getattr(config.cyclist, field)
    return out


# ---------------------------------------------------------------------------------------------
# Batched filter algebra (M tracks)


def _q_blocks(dt: float, order: int) -> FloatArray:
    """Per-axis white-noise covariance of an integrator chain of ``order`` states (2 or 3)."""
    if order == 3:
        return np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6],
                         [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                         [dt**3 / 6, dt**2 / 2, dt]])
    return np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])


def linear_transition(dt: float, model: MotionModel) -> tuple[FloatArray, FloatArray]:
    """State transition and unit process noise of the CA / CV models.

    Args:
        dt: time step, s.
        model: ``CA`` or ``CV``.

    Returns:
        (6, 6) ``F`` and (6, 6) ``Q`` for ``q = 1`` on state ``[x, y, vx, vy, ax, ay]``.
    """
    f = np.eye(6)
    f[0, 2] = f[1, 3] = dt
    q = np.zeros((6, 6))
    if model is MotionModel.CA:
        f[0, 4] = f[1, 5] = 0.5 * dt * dt
        f[2, 4] = f[3, 5] = dt
        blk = _q_blocks(dt, 3)
        for axis in (0, 1):
            idx = np.array([axis, axis + 2, axis + 4])
            q[np.ix_(idx, idx)] = blk
    else:
        f[4, 4] = f[5, 5] = 0.0
        blk = _q_blocks(dt, 2)
        for axis in (0, 1):
            idx = np.array([axis, axis + 2])
            q[np.ix_(idx, idx)] = blk
    return f, q


def ctra_predict(
    state: FloatArray, cov: FloatArray, dt: float, q: FloatArray, q_yaw: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """EKF prediction of the CTRA model.

    Args:
        state: (M, 6) ``[x, y, θ, v, ω, a]``.
        cov: (M, 6, 6) covariances.
        dt: time step, s.
        q: (M,) jerk densities.
        q_yaw: (M,) yaw-acceleration densities.

    Returns:
        Predicted (M, 6) states and (M, 6, 6) covariances.
    """
    x, y, th, v, om, a = state.T
    thm = th + 0.5 * om * dt
    d = v * dt + 0.5 * a * dt * dt
    c, s = np.cos(thm), np.sin(thm)
    new = np.stack([x + d * c, y + d * s, _wrap(th + om * dt), v + a * dt, om, a], axis=1)
    m = len(state)
    jac = np.broadcast_to(np.eye(6), (m, 6, 6)).copy()
    jac[:, 0, 2], jac[:, 0, 3], jac[:, 0, 4], jac[:, 0, 5] = -d * s, dt * c, -d * s * dt / 2, c * dt**2 / 2
    jac[:, 1, 2], jac[:, 1, 3], jac[:, 1, 4], jac[:, 1, 5] = d * c, dt * s, d * c * dt / 2, s * dt**2 / 2
    jac[:, 2, 4] = dt
    jac[:, 3, 5] = dt
    blk = _q_blocks(dt, 2)
    qm = np.zeros((m, 6, 6))
    for (i, j), (bi, bj) in (((3, 3), (0, 0)), ((3, 5), (0, 1)), ((5, 3), (1, 0)), ((5, 5), (1, 1))):
        qm[:, i, j] = q * blk[bi, bj]  # speed / acceleration chain driven by jerk
        qm[:, i - 1, j - 1] = q_yaw * blk[bi, bj]  # heading / turn-rate chain
    # Position noise from the jerk acting through the heading: project the speed noise.
    pos_var = q * dt**5 / 20
    qm[:, 0, 0] += pos_var
    qm[:, 1, 1] += pos_var
    cov = jac @ cov @ np.swapaxes(jac, 1, 2) + qm
    return new, 0.5 * (cov + np.swapaxes(cov, 1, 2))


@numba.njit(cache=True)
def _ctra_predict_inplace(state: np.ndarray, cov: np.ndarray, dt: float, q: np.ndarray,
                          q_yaw: np.ndarray) -> None:
    """Compiled, in-place :func:`ctra_predict` (same algebra, one track at a time)."""
    b00 = dt**3 / 3.0
    b01 = dt**2 / 2.0
    b11 = dt
    jac = np.eye(6)
    tmp = np.empty((6, 6))
    for i in range(state.shape[0]):
        th = state[i, 2]
        v = state[i, 3]
        om = state[i, 4]
        a = state[i, 5]
        thm = th + 0.5 * om * dt
        d = v * dt + 0.5 * a * dt * dt
        c = np.cos(thm)
        s = np.sin(thm)
        state[i, 0] += d * c
        state[i, 1] += d * s
        state[i, 2] = (th + om * dt + np.pi) % (2.0 * np.pi) - np.pi
        state[i, 3] = v + a * dt
        jac[0, 2] = -d * s
        jac[0, 3] = dt * c
        jac[0, 4] = -d * s * dt / 2.0
        jac[0, 5] = c * dt * dt / 2.0
        jac[1, 2] = d * c
        jac[1, 3] = dt * s
        jac[1, 4] = d * c * dt / 2.0
        jac[1, 5] = s * dt * dt / 2.0
        jac[2, 4] = dt
        jac[3, 5] = dt
        p = cov[i]
        for r in range(6):
            for k in range(6):
                acc = 0.0
                for m in range(6):
                    acc += jac[r, m] * p[m, k]
                tmp[r, k] = acc
        for r in range(6):
            for k in range(r, 6):
                acc = 0.0
                for m in range(6):
                    acc += tmp[r, m] * jac[k, m]
                p[r, k] = acc
                p[k, r] = acc
        pos_var = q[i] * dt**5 / 20.0
        p[0, 0] += pos_var
        p[1, 1] += pos_var
        p[3, 3] += q[i] * b00
        p[3, 5] += q[i] * b01
        p[5, 3] += q[i] * b01
        p[5, 5] += q[i] * b11
        p[2, 2] += q_yaw[i] * b00
        p[2, 4] += q_yaw[i] * b01
        p[4, 2] += q_yaw[i] * b01
        p[4, 4] += q_yaw[i] * b11


@numba.njit(cache=True)
def _ctra_update_inplace(state: np.ndarray, cov: np.ndarray, index: np.ndarray,
                         measured: np.ndarray, var: np.ndarray) -> None:
    """Compiled, in-place :func:`kalman_update` of ``[x, y, θ]`` (θ's innovation wrapped).

    Args:
        state: (M, 6), updated in place.
        cov: (M, 6, 6), updated in place.
        index: (K,) updated tracks.
        measured: (K, 3) measured x, y, heading.
        var: (K, 3) measurement variances.
    """
    sm = np.empty((3, 3))
    inv = np.empty((3, 3))
    gain = np.empty((6, 3))
    innov = np.empty(3)
    for k in range(len(index)):
        i = index[k]
        p = cov[i]
        for r in range(3):
            for c in range(3):
                sm[r, c] = p[r, c]
            sm[r, r] += var[k, r]
            innov[r] = measured[k, r] - state[i, r]
        innov[2] = (innov[2] + np.pi) % (2.0 * np.pi) - np.pi
        det = (sm[0, 0] * (sm[1, 1] * sm[2, 2] - sm[1, 2] * sm[2, 1])
               - sm[0, 1] * (sm[1, 0] * sm[2, 2] - sm[1, 2] * sm[2, 0])
               + sm[0, 2] * (sm[1, 0] * sm[2, 1] - sm[1, 1] * sm[2, 0]))
        inv[0, 0] = (sm[1, 1] * sm[2, 2] - sm[1, 2] * sm[2, 1]) / det
        inv[0, 1] = (sm[0, 2] * sm[2, 1] - sm[0, 1] * sm[2, 2]) / det
        inv[0, 2] = (sm[0, 1] * sm[1, 2] - sm[0, 2] * sm[1, 1]) / det
        inv[1, 0] = (sm[1, 2] * sm[2, 0] - sm[1, 0] * sm[2, 2]) / det
        inv[1, 1] = (sm[0, 0] * sm[2, 2] - sm[0, 2] * sm[2, 0]) / det
        inv[1, 2] = (sm[0, 2] * sm[1, 0] - sm[0, 0] * sm[1, 2]) / det
        inv[2, 0] = (sm[1, 0] * sm[2, 1] - sm[1, 1] * sm[2, 0]) / det
        inv[2, 1] = (sm[0, 1] * sm[2, 0] - sm[0, 0] * sm[2, 1]) / det
        inv[2, 2] = (sm[0, 0] * sm[1, 1] - sm[0, 1] * sm[1, 0]) / det
        for r in range(6):
            for c in range(3):
                gain[r, c] = p[r, 0] * inv[0, c] + p[r, 1] * inv[1, c] + p[r, 2] * inv[2, c]
        for r in range(6):
            state[i, r] += gain[r, 0] * innov[0] + gain[r, 1] * innov[1] + gain[r, 2] * innov[2]
        state[i, 2] = (state[i, 2] + np.pi) % (2.0 * np.pi) - np.pi
        # P -= K (H P); H P is the first three rows of P (read before writing).
        hp = p[:3, :].copy()
        for r in range(6):
            for c in range(6):
                p[r, c] -= gain[r, 0] * hp[0, c] + gain[r, 1] * hp[1, c] + gain[r, 2] * hp[2, c]
        for r in range(6):
            for c in range(r + 1, 6):
                sym = 0.5 * (p[r, c] + p[c, r])
                p[r, c] = sym
                p[c, r] = sym


def kalman_update(
    state: FloatArray,
    cov: FloatArray,
    measured: FloatArray,
    meas_idx: tuple[int, ...],
    meas_var: FloatArray,
    angle_col: int | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Batched KF update with a measurement that selects state components.

    Args:
        state: (K, S) states.
        cov: (K, S, S) covariances.
        measured: (K, D) measurements of ``state[:, meas_idx]``.
        meas_idx: the D measured state components.
        meas_var: (K, D) measurement variances (diagonal R).
        angle_col: measurement column that is an angle (its innovation is wrapped).

    Returns:
        Updated (K, S) states and (K, S, S) covariances.
    """
    idx = list(meas_idx)
    innov = measured - state[:, idx]
    if angle_col is not None:
        innov[:, angle_col] = _wrap(innov[:, angle_col])
    ph = cov[:, :, idx]  # (K, S, D) = P H^T
    s = ph[:, idx, :] + meas_var[:, :, None] * np.eye(len(idx))
    gain = ph @ np.linalg.inv(s)  # (K, S, D)
    state = state + np.einsum("ksd,kd->ks", gain, innov)
    cov = cov - gain @ ph.transpose(0, 2, 1)
    return state, 0.5 * (cov + np.swapaxes(cov, 1, 2))


@numba.njit(cache=True)
def _axis_predict(state: np.ndarray, cov: np.ndarray, f3: np.ndarray, q3: np.ndarray,
                  q: np.ndarray) -> None:
    """In-place CA / CV prediction, one axis at a time.

    With a diagonal measurement noise, per-axis process noise and a diagonal initial covariance
    the x and y chains never correlate, so the (6, 6) covariance is two (3, 3) blocks on
    ``(x, vx, ax)`` and ``(y, vy, ay)``; this works on those blocks (exactly what the dense
    algebra gives, a fraction of the cost).

    Args:
        state: (M, 6) ``[x, y, vx, vy, ax, ay]``, updated in place.
        cov: (M, 6, 6), updated in place.
        f3: (3, 3) per-axis transition.
        q3: (3, 3) per-axis unit process noise.
        q: (M,) noise densities.
    """
    tmp = np.empty((3, 3))
    blk = np.empty((3, 3))
    for i in range(state.shape[0]):
        for a in range(2):
            s0, s1, s2 = state[i, a], state[i, a + 2], state[i, a + 4]
            state[i, a] = f3[0, 0] * s0 + f3[0, 1] * s1 + f3[0, 2] * s2
            state[i, a + 2] = f3[1, 0] * s0 + f3[1, 1] * s1 + f3[1, 2] * s2
            state[i, a + 4] = f3[2, 0] * s0 + f3[2, 1] * s1 + f3[2, 2] * s2
            for r in range(3):
                for c in range(3):
                    blk[r, c] = cov[i, a + 2 * r, a + 2 * c]
            for r in range(3):
                for c in range(3):
                    tmp[r, c] = f3[r, 0] * blk[0, c] + f3[r, 1] * blk[1, c] + f3[r, 2] * blk[2, c]
            for r in range(3):
                for c in range(3):
                    cov[i, a + 2 * r, a + 2 * c] = (tmp[r, 0] * f3[c, 0] + tmp[r, 1] * f3[c, 1]
                                                    + tmp[r, 2] * f3[c, 2] + q[i] * q3[r, c])


@numba.njit(cache=True)
def _axis_update(state: np.ndarray, cov: np.ndarray, index: np.ndarray, measured: np.ndarray,
                 var: np.ndarray) -> None:
    """In-place CA / CV update of tracks ``index`` with measured centres (see _axis_predict).

    Args:
        state: (M, 6), updated in place.
        cov: (M, 6, 6), updated in place.
        index: (K,) updated tracks.
        measured: (K, 2) measured centres.
        var: (K,) measurement variance per axis.
    """
    gain = np.empty(3)
    for k in range(len(index)):
        i = index[k]
        for a in range(2):
            s = cov[i, a, a] + var[k]
            for r in range(3):
                gain[r] = cov[i, a + 2 * r, a] / s
            innov = measured[k, a] - state[i, a]
            for r in range(3):
                state[i, a + 2 * r] += gain[r] * innov
            p0 = np.empty(3)
            for c in range(3):
                p0[c] = cov[i, a, a + 2 * c]
            for r in range(3):
                for c in range(3):
                    cov[i, a + 2 * r, a + 2 * c] -= gain[r] * p0[c]


@numba.njit(cache=True)
def _flip_delta_scalar(yaw: float, reference: float) -> float:
    """:func:`flip_delta` of one heading (the same operations, so the same bits)."""
    d = (yaw - reference + np.pi) % (2.0 * np.pi) - np.pi
    if d > 0.5 * np.pi:
        return d - np.pi
    if d < -0.5 * np.pi:
        return d + np.pi
    return d


@numba.njit(cache=True)
def _update_tracks(state: np.ndarray, cov: np.ndarray, z: np.ndarray, size: np.ndarray,
                   yaw: np.ndarray, ti: np.ndarray, di: np.ndarray, boxes: np.ndarray,
                   types: np.ndarray, tables: np.ndarray, ctra: bool) -> None:
    """In-place KF update and box smoothing of tracks ``ti`` with detections ``di``.

    Builds the measurements (centre, and for CTRA the heading within 90° of the course, its
    innovation wrapped) and per-class variances, runs :func:`_ctra_update_inplace` or
    :func:`_axis_update`, then the exponential averages of z, size and the flip-corrected heading.

    Args:
        state: (M, 6), updated in place.
        cov: (M, 6, 6), updated in place.
        z: (M,) centre heights, updated in place.
        size: (M, 3) sizes, updated in place.
        yaw: (M,) box headings, updated in place.
        ti: (K,) updated tracks.
        di: (K,) their detections.
        boxes: (N, 7) detection boxes.
        types: (M,) track types.
        tables: (4, 5) per-type ``r_pos``, ``r_yaw``, ``smooth_size``, ``smooth_yaw``.
        ctra: whether the state is CTRA's (else CA / CV).
    """
    k = len(ti)
    if ctra:
        meas = np.empty((k, 3))
        var = np.empty((k, 3))
        for e in range(k):
            i = ti[e]
            j = di[e]
            r_pos = tables[0, types[i]]
            r_yaw = tables[1, types[i]]
            th = state[i, 2]
            meas[e, 0] = boxes[j, 0]
            meas[e, 1] = boxes[j, 1]
            meas[e, 2] = th + _flip_delta_scalar(boxes[j, 6], th)  # within 90° of the course
            var[e, 0] = r_pos * r_pos
            var[e, 1] = r_pos * r_pos
            var[e, 2] = r_yaw * r_yaw
        _ctra_update_inplace(state, cov, ti, meas, var)
    else:
        meas = np.empty((k, 2))
        var2 = np.empty(k)
        for e in range(k):
            r_pos = tables[0, types[ti[e]]]
            meas[e, 0] = boxes[di[e], 0]
            meas[e, 1] = boxes[di[e], 1]
            var2[e] = r_pos * r_pos
        _axis_update(state, cov, ti, meas, var2)
    two_pi = 2.0 * np.pi
    for e in range(k):
        i = ti[e]
        j = di[e]
        w_size = tables[2, types[i]]
        w_yaw = tables[3, types[i]]
        z[i] += w_size * (boxes[j, 2] - z[i])
        for c in range(3):
            size[i, c] += w_size * (boxes[j, 3 + c] - size[i, c])
        d = _flip_delta_scalar(boxes[j, 6], yaw[i])
        yaw[i] = (yaw[i] + w_yaw * d + np.pi) % two_pi - np.pi


@numba.njit(cache=True)
def _align_ctra(state: np.ndarray, yaw: np.ndarray, types: np.ndarray,
                align_speed: np.ndarray) -> None:
    """Turns the box heading of CTRA tracks faster than ``align_speed`` to their course."""
    for i in range(len(yaw)):
        v = state[i, 3]  # the state holds an axis θ and the signed speed v along it
        if abs(v) > align_speed[types[i]]:
            course = state[i, 2] if v >= 0.0 else state[i, 2] + np.pi
            yaw[i] = (course + _flip_delta_scalar(yaw[i], course) + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True)
def _align_to(yaw: np.ndarray, index: np.ndarray, course: np.ndarray) -> None:
    """``yaw[index]`` turned by 180° where more than 90° from ``course``, then set to it."""
    for k in range(len(index)):
        i = index[k]
        yaw[i] = (course[k] + _flip_delta_scalar(yaw[i], course[k]) + np.pi) % (
            2.0 * np.pi) - np.pi


@numba.njit(cache=True)
def _ctra_motion(state: np.ndarray, cos_th: np.ndarray, sin_th: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) velocity ``v (cos θ, sin θ)`` and acceleration of CTRA states."""
    m = state.shape[0]
    speed = np.empty((m, 2))
    accel = np.empty((m, 2))
    for i in range(m):
        v = state[i, 3]
        om = state[i, 4]
        a = state[i, 5]
        c = cos_th[i]
        s = sin_th[i]
        speed[i, 0] = v * c
        speed[i, 1] = v * s
        accel[i, 0] = a * c - v * om * s
        accel[i, 1] = a * s + v * om * c
    return speed, accel


@numba.njit(cache=True)
def _track_boxes(state: np.ndarray, z: np.ndarray, size: np.ndarray, yaw: np.ndarray
                 ) -> np.ndarray:
    """(M, 7) boxes of the tracks."""
    m = state.shape[0]
    out = np.empty((m, 7))
    for i in range(m):
        out[i, 0] = state[i, 0]
        out[i, 1] = state[i, 1]
        out[i, 2] = z[i]
        out[i, 3] = size[i, 0]
        out[i, 4] = size[i, 1]
        out[i, 5] = size[i, 2]
        out[i, 6] = yaw[i]
    return out


_MODEL_CODE = {MotionModel.CA: 0, MotionModel.CV: 1, MotionModel.CTRA: 2}


@numba.njit(cache=True)
def _with_births(state: np.ndarray, cov: np.ndarray, z: np.ndarray, size: np.ndarray,
                 yaw: np.ndarray, boxes: np.ndarray, di: np.ndarray, det_types: np.ndarray,
                 tables: np.ndarray, model: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The track arrays with B new tracks appended, started at detections ``di``.

    A new track sits at its detection with zero motion (CTRA: the box heading as course) and a
    diagonal covariance from the per-class ``r_pos``, ``r_yaw``, ``p0_*`` (paper §III-D).

    Args:
        state: (M, 6) states.
        cov: (M, 6, 6) covariances.
        z: (M,) centre heights.
        size: (M, 3) sizes.
        yaw: (M,) box headings.
        boxes: (N, 7) detection boxes.
        di: (B,) the detections that start tracks.
        det_types: (N,) detection types.
        tables: (5, 5) per-type ``r_pos``, ``r_yaw``, ``p0_vel``, ``p0_omega``, ``p0_acc``.
        model: 0 CA, 1 CV, 2 CTRA (:data:`_MODEL_CODE`).

    Returns:
        The (M + B)-row arrays.
    """
    m = len(z)
    n = m + len(di)
    new_state = np.zeros((n, 6))
    new_cov = np.zeros((n, 6, 6))
    new_z = np.empty(n)
    new_size = np.empty((n, 3))
    new_yaw = np.empty(n)
    new_state[:m] = state
    new_cov[:m] = cov
    new_z[:m] = z
    new_size[:m] = size
    new_yaw[:m] = yaw
    for k in range(len(di)):
        i = m + k
        j = di[k]
        t = det_types[j]
        r_pos = tables[0, t]
        p0_vel = tables[2, t]
        p0_acc = tables[4, t]
        new_state[i, 0] = boxes[j, 0]
        new_state[i, 1] = boxes[j, 1]
        new_cov[i, 0, 0] = r_pos * r_pos
        new_cov[i, 1, 1] = r_pos * r_pos
        if model == 2:
            new_state[i, 2] = boxes[j, 6]
            new_cov[i, 2, 2] = tables[1, t] * tables[1, t]
            new_cov[i, 3, 3] = p0_vel * p0_vel
            new_cov[i, 4, 4] = tables[3, t] * tables[3, t]
            new_cov[i, 5, 5] = p0_acc * p0_acc
        else:
            new_cov[i, 2, 2] = p0_vel * p0_vel
            new_cov[i, 3, 3] = p0_vel * p0_vel
            if model == 0:
                new_cov[i, 4, 4] = p0_acc * p0_acc
                new_cov[i, 5, 5] = p0_acc * p0_acc
        new_z[i] = boxes[j, 2]
        for c in range(3):
            new_size[i, c] = boxes[j, 3 + c]
        new_yaw[i] = boxes[j, 6]
    return new_state, new_cov, new_z, new_size, new_yaw


@numba.njit(cache=True)
def _kept(keep: np.ndarray, state: np.ndarray, cov: np.ndarray, z: np.ndarray, size: np.ndarray,
          yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rows ``keep`` of every track array."""
    n = 0
    for i in range(len(keep)):
        n += keep[i]
    new_state = np.empty((n, 6))
    new_cov = np.empty((n, 6, 6))
    new_z = np.empty(n)
    new_size = np.empty((n, 3))
    new_yaw = np.empty(n)
    k = 0
    for i in range(len(keep)):
        if keep[i]:
            new_state[k] = state[i]
            new_cov[k] = cov[i]
            new_z[k] = z[i]
            new_size[k] = size[i]
            new_yaw[k] = yaw[i]
            k += 1
    return new_state, new_cov, new_z, new_size, new_yaw


def _wrap(angle_rad: FloatArray) -> FloatArray:
    """Fast wrap to [-pi, pi] for internal state (outputs go through ``wrap_angle``)."""
    return np.remainder(angle_rad + np.pi, 2.0 * np.pi) - np.pi  # type: ignore[no-any-return]


def flip_delta(yaw: FloatArray, reference: FloatArray) -> FloatArray:
    """Signed difference ``yaw - reference`` after 180° flip correction.

    Args:
        yaw: (K,) headings, rad.
        reference: (K,) reference headings, rad.

    Returns:
        (K,) differences in [-pi/2, pi/2]: a heading more than 90° off is turned by 180° first.
    """
    d = _wrap(yaw - reference)
    return np.where(d > 0.5 * np.pi, d - np.pi, np.where(d < -0.5 * np.pi, d + np.pi, d))  # type: ignore[no-any-return]


def flip_towards(yaw: FloatArray, reference: FloatArray) -> FloatArray:
    """Turns headings by 180° where they are more than 90° from a reference heading.

    Args:
        yaw: (K,) headings, rad.
        reference: (K,) reference headings, rad.

    Returns:
        (K,) headings within 90° of the reference, in [-pi, pi).
    """
    return wrap_angle(reference + flip_delta(yaw, reference))


# ---------------------------------------------------------------------------------------------
# The tracker


class KalmanTracker:
    """The ``kf`` tracker (see the module docstring).

    Args:
        config: the configuration (default: the dataclass defaults; ``build`` loads the shipped,
            tuned TOML).
    """

    name = "kf"

    def __init__(self, config: KalmanConfig | None = None) -> None:
        self.config = config or KalmanConfig()
        c = self.config
        self._lookup = {f: class_table(c, f) for f in (
            "q", "q_yaw", "r_pos", "r_yaw", "p0_vel", "p0_acc", "p0_omega", "giou_min", "max_dist",
            "mahalanobis_max", "smooth_size", "smooth_yaw", "align_speed")}
        self._update_tables = np.stack([self._lookup[f] for f in (
            "r_pos", "r_yaw", "smooth_size", "smooth_yaw")])  # the rows _update_tracks reads
        # admissible iff cost <= gate: 1 - GIoU <= 1 - giou_min, or d² <= mahalanobis_max
        self._gate = (1.0 - self._lookup["giou_min"]
                      if c.association is AssociationMetric.GIOU else self._lookup["mahalanobis_max"])
        self._birth_tables = np.stack([self._lookup[f] for f in (
            "r_pos", "r_yaw", "p0_vel", "p0_omega", "p0_acc")])  # the rows _with_births reads
        self.life = Lifecycle(c.lifecycle)
        self._axis_cache: tuple[float, FloatArray, FloatArray] | None = None
        self.reset()

    @classmethod
    def build(cls, config_path: Path | None = None, checkpoint: Path | None = None) -> KalmanTracker:
        """Registry entry point: loads ``[kf]`` from ``config_path`` (default: shipped config)."""
        del checkpoint  # the KF has no learned weights
        where = str(config_path or packaged_config_path())
        return cls(KalmanConfig.from_dict(load_section(config_path, "kf"), where=where))

    def reset(self) -> None:
        """Forgets all tracks (call between segments)."""
        self.life.reset()
        self.state = np.zeros((0, 6))
        self.cov = np.zeros((0, 6, 6))
        self.z = np.zeros(0)
        self.size = np.zeros((0, 3))
        self.yaw = np.zeros(0)
        self.last_micros: int | None = None

    # -- motion model -------------------------------------------------------------------------

    @property
    def _ctra(self) -> bool:
        return self.config.motion_model is MotionModel.CTRA

    def _predict(self, dt: float) -> None:
        types = self.life.types
        q = self._lookup["q"][types]
        if self._ctra:
            _ctra_predict_inplace(self.state, self.cov, dt, q, self._lookup["q_yaw"][types])
            return
        if self._axis_cache is None or self._axis_cache[0] != dt:
            f, q_unit = linear_transition(dt, self.config.motion_model)
            axis = np.array([0, 2, 4])
            self._axis_cache = (dt, f[np.ix_(axis, axis)].copy(), q_unit[np.ix_(axis, axis)].copy())
        _axis_predict(self.state, self.cov, self._axis_cache[1], self._axis_cache[2], q)

    def _xy(self) -> FloatArray:
        return self.state[:, :2]

    def _motion(self) -> tuple[FloatArray, FloatArray]:
        """(M, 2) world velocity and (M, 2) world acceleration of the tracks."""
        if self._ctra:
            th = self.state[:, 2]
            return _ctra_motion(self.state, np.cos(th), np.sin(th))  # type: ignore[no-any-return]
        return self.state[:, 2:4], self.state[:, 4:6]

    def _boxes(self) -> FloatArray:
        return _track_boxes(self.state, self.z, self.size, self.yaw)  # type: ignore[no-any-return]

    def _innovation_cov(self) -> FloatArray:
        r = self._lookup["r_pos"][self.life.types] ** 2
        return self.cov[:, :2, :2] + r[:, None, None] * np.eye(2)

    # -- association --------------------------------------------------------------------------

    def _pairs(self, det: WorldDetections, usable: np.ndarray
               ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], FloatArray]:
        """Candidate (track, detection) pairs with the ``usable`` detections, and (M,) gates.

        The pairs are row-major ``(track, detection, cost)`` lists
        (:func:`~sttrack.tracking.association.assign_pairs`); with GIoU only the few pairs near
        each track are ever computed, so no (M, N) matrix is built.
        """
        types = self.life.types
        if self.config.association is AssociationMetric.GIOU:
            pairs = giou_pairs(self._boxes(), det.boxes, types, det.types,
                               self._lookup["max_dist"][types], self._lookup["giou_min"][types],
                               usable)
            return pairs, self._gate[types]
        cost = mahalanobis_cost(self._innovation_cov(), self._xy(), det.boxes[:, :2], types,
                                det.types)
        ii, jj = np.nonzero(np.isfinite(cost) & usable)  # row-major
        return (ii, jj, cost[ii, jj]), self._gate[types]

    def _associate(self, det: WorldDetections) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Two-stage association; returns matched tracks, their detections, unmatched high dets."""
        c = self.config
        usable = det.scores >= c.low_score
        high = det.scores >= c.high_score  # within usable: low_score <= high_score
        pairs, gate = self._pairs(det, usable)  # one list of pairs serves both stages
        types = self.life.types
        every_track = np.ones(len(types), bool)
        tracks, dets = assign_pairs(pairs, types, det.types, gate, every_track, high)
        new = high.copy()
        new[dets] = False
        if c.two_stage and len(tracks) < len(types):
            low = usable & ~high
            if low.any():
                every_track[tracks] = False  # now: the tracks left by stage 1
                t2, d2 = assign_pairs(pairs, types, det.types, gate, every_track, low)
                tracks, dets = np.concatenate([tracks, t2]), np.concatenate([dets, d2])
        return tracks, dets, np.flatnonzero(new)

    # -- update -------------------------------------------------------------------------------

    def _update(self, ti: np.ndarray, det: WorldDetections, di: np.ndarray) -> None:
        if len(ti) == 0:
            return
        _update_tracks(self.state, self.cov, self.z, self.size, self.yaw, ti, di, det.boxes,
                       self.life.types, self._update_tables, self._ctra)

    def _align_heading(self) -> None:
        align = self._lookup["align_speed"]
        if self._ctra:
            _align_ctra(self.state, self.yaw, self.life.types, align)
            return
        align = align[self.life.types]
        vx, vy = self.state[:, 2], self.state[:, 3]
        fast = np.flatnonzero(vx * vx + vy * vy > align * align)
        if len(fast):
            _align_to(self.yaw, fast, np.arctan2(vy[fast], vx[fast]))

    def _birth(self, det: WorldDetections, di: np.ndarray) -> np.ndarray:
        """Starts tracks from the unmatched detections ``di`` that pass the birth score.

        Returns:
            The detections that started tracks (appended in this order).
        """
        di = di[self.life.birth_mask(det.scores[di])]
        if len(di) == 0:
            return di
        self.life.birth(det.types[di], det.scores[di])
        self.state, self.cov, self.z, self.size, self.yaw = _with_births(
            self.state, self.cov, self.z, self.size, self.yaw, det.boxes, di, det.types,
            self._birth_tables, _MODEL_CODE[self.config.motion_model])
        return di

    def _compact(self) -> np.ndarray:
        keep = self.life.compact()
        self.state, self.cov, self.z, self.size, self.yaw = _kept(
            keep, self.state, self.cov, self.z, self.size, self.yaw)
        return keep

    def _output_motion(self) -> tuple[FloatArray, FloatArray]:
        """(M, 2) velocity and (M, 2) acceleration written for the tracks (world axes)."""
        return self._motion()

    def step(self, frame: Frame) -> BoxTable:
        """Predicts, associates, updates, manages the life cycle, returns confirmed tracks.

        Args:
            frame: the next frame of the segment.

        Returns:
            TRACKS-kind table of the frame's confirmed tracks (vehicle frame).
        """
        check_frame_order(self.last_micros, frame)
        if self.last_micros is not None and len(self.life):
            self._predict((frame.timestamp_micros - self.last_micros) * 1e-6)
        self.last_micros = frame.timestamp_micros
        det = detections_in_world(frame)
        ti, di, new = self._associate(det)
        self._update(ti, det, di)
        self.life.update(ti, det.scores[di])
        self._compact()
        self._birth(det, new)
        self._align_heading()
        out = np.flatnonzero(self.life.output_mask())
        speed, accel = self._output_motion()
        return tracks_table(frame, self.life.id_strings(out), self.life.types[out],
                            self._boxes()[out], self.life.scores[out], speed[out], accel[out])


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {value!r} as a TOML scalar")


def to_toml(sections: dict[str, dict[str, Any]], header: str = "") -> str:
    """Writes nested config dicts (scalars and sub-tables) as TOML text.

    Args:
        sections: top-level table name -> :meth:`FrozenConfig.to_dict` output.
        header: comment lines put at the top (without ``#``).

    Returns:
        TOML text that :func:`load_section` reads back to the same dicts.
    """
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]

    def table(name: str, data: dict[str, Any]) -> None:
        scalars = {k: v for k, v in data.items() if not isinstance(v, dict)}
        quoted = ".".join(f'"{p}"' if "-" in p else p for p in name.split("."))
        lines.append("")
        lines.append(f"[{quoted}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in data.items():
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for name, data in sections.items():
        table(name, data)
    return "\n".join(lines).lstrip("\n") + "\n"
