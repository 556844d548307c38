"""``ckpt=`` naming something that is not a Lightning checkpoint: one line that says what it is."""

from __future__ import annotations

import argparse

import pytest
import torch

from twopoint.errors import TwopointError
from twopoint.models.common.checkpoints import load_checkpoint


def test_a_text_file_is_not_a_torch_checkpoint(tmp_path) -> None:
    p = tmp_path / "last.ckpt"
    p.write_text("epoch=3 step=100\n")
    with pytest.raises(TwopointError, match=r"last.ckpt: not a torch checkpoint \(it starts with"):
        load_checkpoint(p)
    p.write_bytes(b"")
    with pytest.raises(TwopointError, match="not a torch checkpoint .an empty file"):
        load_checkpoint(p)


def test_a_pickle_with_code_is_refused_without_advice_to_run_it(tmp_path) -> None:
    p = tmp_path / "model.ckpt"
    torch.save({"state_dict": {}, "odd": argparse.Namespace(lr=0.1)}, p)
    with pytest.raises(TwopointError, match="not a weights-only checkpoint") as exc:
        load_checkpoint(p)
    msg = str(exc.value)
    assert "\n" not in msg and "weights_only=False" not in msg and "argparse.Namespace" in msg
    torch.save({"state_dict": {"w": torch.zeros(2)}}, p)
    assert load_checkpoint(p)["state_dict"]["w"].shape == (2,)
