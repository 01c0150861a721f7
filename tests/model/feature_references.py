"""The numpy compositions that the online tracker's compiled feature kernels replace.

Shared by ``tests/model/test_features_fast.py`` (each kernel against its reference) and
``tests/tracking/test_stt_fast_step.py`` (the whole step with the references swapped in).
"""

from __future__ import annotations

import numpy as np

from sttrack.model import features as F


def history_reference(hist_static, hist_rec, hist_time, hist_valid, t_eff, t_now):
    """:func:`sttrack.model.features.history_frame_features` from the training-time functions."""
    valid = hist_valid[:, :t_eff]
    origin = hist_rec[:, 0, :3].copy()
    yaw = F.reference_yaw(hist_rec[:, :t_eff], valid)
    dt = np.where(valid, hist_time[:, :t_eff] - t_now, 0.0)
    feats = hist_static[:, :t_eff].copy()
    F.write_frame_features(feats, hist_rec[:, :t_eff], dt, origin[:, None, :], yaw[:, None])
    feats[~valid] = 0.0
    return feats, dt.astype(np.float32), origin, yaw


def pair_reference(static, rec, cols, rows, dt, origin, yaw):
    """:func:`sttrack.model.features.pair_frame_features` from :func:`write_frame_features`."""
    feats = static[cols]
    F.write_frame_features(feats, rec[cols], np.full(len(cols), dt), origin[rows], yaw[rows])
    return feats
