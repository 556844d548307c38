"""Reading Lightning checkpoints safely and refusing one that belongs to another model or shape.

Checkpoints are read with ``torch.load(..., weights_only=True)``: tensors and plain values only,
no pickled code. Every model module saves ``model_name`` and its network config (plain values) as
hyperparameters, which is what :func:`check_compatible` compares.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from twopoint.atomic import write_bytes
from twopoint.errors import TwopointError

_ZIP = b"PK\x03\x04"  # torch.save's zip format (torch >= 1.6)
_PICKLE = b"\x80"  # the legacy format: a pickle's PROTO opcode


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's checkpoint writer, atomically: the checkpoint is serialised in memory (as
    Lightning's own writer does), then written to ``.<name>.partial``, fsynced and renamed. On a
    full disk no truncated ``best-*.ckpt`` stays under its name, and the error names the file."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: Any, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None:
            raise TypeError("AtomicCheckpointIO.save_checkpoint takes no storage_options")
        buf = io.BytesIO()
        torch.save(checkpoint, buf)
        write_bytes(path, buf.getbuffer())


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict at ``path`` (on the CPU); TwopointError if it is not a plain one."""
    p = Path(path)
    if not p.is_file():
        raise TwopointError(f"{path}: no such checkpoint file")
    with open(p, "rb") as f:
        head = f.read(4)
    if not (head.startswith(_ZIP) or head[:1] == _PICKLE):  # torch.save writes one of these
        what = "an empty file" if not head else f"it starts with {head!r}"
        raise TwopointError(f"{path}: not a torch checkpoint ({what}; a .ckpt of twopoint train?)")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        # PyTorch's text advises weights_only=False, i.e. running the file's code: not offered
        text = str(exc).strip()
        why = next((ln.strip() for ln in text.splitlines() if "Unsupported" in ln), "")
        why = why.split(" was not an allowed global")[0].split(". Please")[0]
        why = f" ({why[:120]})" if why else ""
        raise TwopointError(
            f"{path}: not a weights-only checkpoint: it holds pickled objects besides tensors "
            f"and plain values{why}, which twopoint does not load"
        ) from None
    except (RuntimeError, EOFError, ValueError, OSError) as exc:
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TwopointError(f"{path}: not a torch checkpoint ({why[:160]})") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("state_dict"), dict):
        raise TwopointError(f"{path}: not a Lightning checkpoint (no state_dict)")
    return ckpt


def check_compatible(ckpt: dict[str, Any], module: L.LightningModule, path: str | Path) -> None:
    """TwopointError unless ``ckpt`` holds ``module``'s model with the same parameter shapes."""
    hp = ckpt.get("hyper_parameters") or {}
    want = module.hparams.get("model_name")
    got = hp.get("model_name") if isinstance(hp, dict) else None
    if got != want:
        raise TwopointError(f"{path}: a checkpoint of model {got or 'unknown'}, not {want}")
    ours = module.state_dict()
    theirs = ckpt["state_dict"]
    net = hp.get("net")
    for k, v in ours.items():
        if k not in theirs:
            raise TwopointError(
                f"{path}: another shape of {want}: no {k} in the checkpoint (its net: {net})"
            )
        t = theirs[k]
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != tuple(v.shape):
            shape = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise TwopointError(
                f"{path}: another shape of {want}: {k} is {shape} in the checkpoint, "
                f"{tuple(v.shape)} in the model config (the checkpoint's net: {net})"
            )
    extra = sorted(set(theirs) - set(ours))
    if extra:
        raise TwopointError(
            f"{path}: another shape of {want}: {extra[0]} is not in the model config "
            f"(the checkpoint's net: {net})"
        )
