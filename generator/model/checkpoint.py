"""Player-model checkpoints: plain dicts of tensors, numbers and strings, loaded with ``weights_only=True``.

A checkpoint records what it was trained on (the play source's identity and the split's fingerprint), the
model and training configs, the step, the optimiser and EMA state and the training curve so far, so a killed
run resumes exactly and a checkpoint is never used with a world or preset it does not belong to.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch

from generator.errors import ModelError
from generator.io import write_bytes_atomic

from .config import ModelConfig

FORMAT = "psp-player-model"
FORMAT_VERSION = 1


def save_checkpoint(path: str | Path, state: dict) -> None:
    """``torch.save`` of ``state`` (plus the format tag) to ``path`` atomically."""
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, **state}, buf)
    write_bytes_atomic(path, buf.getvalue())


def load_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """Read a checkpoint safely (no arbitrary unpickling) and check its format."""
    path = Path(path)
    if not path.exists():
        raise ModelError("no trained player model", file=path, hint="train one with `psp train-generator`")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many kinds on a damaged or foreign file
        raise ModelError(
            f"unreadable checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})",
            file=path,
            hint="delete it and train again",
        ) from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise ModelError(
            f"not a psp player-model checkpoint (format {ck.get('format') if isinstance(ck, dict) else None!r})",
            file=path,
            field="format",
        )
    if ck.get("format_version") != FORMAT_VERSION:
        raise ModelError(
            f"checkpoint format version {ck.get('format_version')}, this code reads {FORMAT_VERSION}",
            file=path,
            field="format_version",
            hint="train again with this version of psp",
        )
    return ck


def check_compatible(
    ck: dict,
    path: str | Path,
    identity: dict | None = None,
    preset: str | None = None,
    model_cfg: ModelConfig | None = None,
) -> None:
    """Raise a ModelError naming the first thing in which checkpoint ``ck`` differs from what is asked."""
    if preset is not None and ck["model_config"].get("preset") != preset:
        raise ModelError(
            f"checkpoint was trained with preset {ck['model_config'].get('preset')!r}, not {preset!r}",
            file=path,
            field="preset",
            hint=f"use --preset {ck['model_config'].get('preset')} or train into another workspace",
        )
    # a checkpoint from before a field was added holds the field's default
    stored = {**ModelConfig().to_dict(), **ck["model_config"]}
    if model_cfg is not None and stored != model_cfg.to_dict():
        diff = sorted(k for k, v in model_cfg.to_dict().items() if stored.get(k) != v)
        raise ModelError(f"checkpoint's model config differs in {', '.join(diff)}", file=path, field="model_config")
    if identity is not None:
        for key in sorted(set(identity) | set(ck.get("identity", {}))):
            if ck.get("identity", {}).get(key) != identity.get(key):
                raise ModelError(
                    f"checkpoint belongs to other data: {key} is {ck.get('identity', {}).get(key)!r} "
                    f"there, {identity.get(key)!r} here",
                    file=path,
                    field=f"identity.{key}",
                    hint="train again for this workspace (delete the generator folder)",
                )
