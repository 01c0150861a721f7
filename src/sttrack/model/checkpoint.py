"""STT checkpoints: weights, frozen configs and training state in one file, saved atomically.

A checkpoint is a ``torch.save`` dict of plain types and tensors only, so it loads with
``torch.load(..., weights_only=True)`` (no arbitrary pickle code runs)::

    {"format": "sttrack-stt", "version": 1, "reference_frame": "track-heading-v1",
     "model_config": JSON str, "train_config": JSON str (or ""),
     "model": state_dict, "training": {...} or absent}

``reference_frame`` names the convention of the features and states the model was trained with
(:data:`sttrack.model.features.FRAME_CONVENTION`); a checkpoint of another convention — one without
the field was trained with ``"ego-axes"`` — is refused rather than run in a frame it never saw.

``training`` holds the optimizer and scheduler state, the step, and whatever the loop needs to
resume exactly. Configs are JSON strings so that they survive the restricted unpickler unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from sttrack.data.io import atomic_open
from sttrack.errors import InputError
from sttrack.model.features import FRAME_CONVENTION
from sttrack.model.modules import ModelConfig, STTModel

FORMAT = "sttrack-stt"
VERSION = 1
LEGACY_FRAME_CONVENTION = "ego-axes"
"""The convention of checkpoints written before the field existed (axes of the ego frame)."""


def save_checkpoint(path: str | Path, model: STTModel, train_config: dict[str, Any] | None = None,
                    training: dict[str, Any] | None = None) -> None:
    """Writes a checkpoint atomically (temporary file in the same folder, then rename).

    Args:
        path: the checkpoint file.
        model: the network (its config is saved with it).
        train_config: the training config as a plain dict (saved for provenance).
        training: optimizer / scheduler / step state for resuming; omit for a shipped model.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "reference_frame": FRAME_CONVENTION,
        "model_config": json.dumps(model.config.to_dict(), sort_keys=True),
        "train_config": json.dumps(train_config or {}, sort_keys=True),
        "model": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
    }
    if training is not None:
        payload["training"] = training
    # To an open file, not a file name: torch.save names the archive's records after the file it
    # is given, which here is a random temporary name, so the same checkpoint got other bytes.
    with atomic_open(path, "wb") as f:
        torch.save(payload, f)


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Loads and checks a checkpoint file safely (``weights_only=True``).

    Returns:
        The payload dict, with ``model_config`` and ``train_config`` parsed into dicts.

    Raises:
        InputError: missing, truncated, corrupt or not an STT checkpoint, or one trained with
            another reference-frame convention (one line).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("checkpoint not found", path=path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for damaged files
        reason = " ".join(str(exc).split())[:160]
        raise InputError(f"not a readable STT checkpoint (truncated or corrupt: "
                         f"{type(exc).__name__}: {reason})", path=path) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise InputError("not an STT checkpoint (no 'sttrack-stt' format marker)", path=path)
    if payload.get("version") != VERSION:
        raise InputError(f"checkpoint version {payload.get('version')} is not supported "
                         f"(this sttrack reads version {VERSION})", path=path)
    frame = payload.get("reference_frame", LEGACY_FRAME_CONVENTION)
    if frame != FRAME_CONVENTION:
        raise InputError(f"checkpoint was trained with reference frame convention {frame!r}, "
                         f"this sttrack uses {FRAME_CONVENTION!r}; retrain it with sttrack train",
                         path=path)
    try:
        payload["model_config"] = json.loads(payload["model_config"])
        payload["train_config"] = json.loads(payload.get("train_config") or "{}")
    except (KeyError, TypeError, json.JSONDecodeError):
        raise InputError("checkpoint has no valid model config", path=path) from None
    return payload  # type: ignore[no-any-return]


def load_model(path: str | Path) -> tuple[STTModel, dict[str, Any]]:
    """Builds the network of a checkpoint, in eval mode.

    Returns:
        The model and the checkpoint payload (see :func:`read_checkpoint`).

    Raises:
        InputError: a bad file, or weights that do not fit the saved config.
    """
    payload = read_checkpoint(path)
    config = ModelConfig.from_dict(payload["model_config"], where=str(path))
    model = STTModel(config)
    try:
        model.load_state_dict(payload["model"])
    except (RuntimeError, KeyError, TypeError) as exc:
        reason = " ".join(str(exc).split())[:160]
        raise InputError(f"checkpoint weights do not fit its model config: {reason}",
                         path=path) from None
    model.eval()
    return model, payload


def strip_training_state(src: str | Path, dst: str | Path) -> None:
    """Writes a copy of a checkpoint without its optimizer state (to ship it: about 1/3 the size).

    Args:
        src: a training checkpoint.
        dst: the file to write (atomically).
    """
    model, payload = load_model(src)
    save_checkpoint(dst, model, payload["train_config"])
