"""Faults of train, eval, export and bundle build (issue 22): keys nobody reads, out= that is a
file, failed runs that leave directories, reruns into a finished out=, two jobs on one out=,
SIGTERM at random points, a full disk. Tiny real training (4-channel net, 2 steps)."""

from __future__ import annotations

import hashlib
import json
import random
import signal
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from cli_helpers import error_line
from cli_helpers import twopoint as _twopoint
from fault_helpers import finish, full_disk, lock_file, signal_after, start, stray, wait_for

TINY = [
    "threads=1",
    "model.net.channels=4",
    "model.net.depth=3",
    "data.batch_size=4",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_model_summary=false",
    "trainer.max_steps=2",
    "trainer.val_check_interval=2",
]


def twopoint(cwd: Path | None, *args: str) -> subprocess.CompletedProcess[str]:
    """The CLI with a long timeout: torch and Lightning take their time to import on a busy
    machine."""
    return _twopoint(cwd, *args, timeout=900)


def _train(runs: Path, out: Path, *extra: str) -> list[str]:
    return ["train", f"data.dirs=[{runs}]", *TINY, f"out={out}", *extra]


def _weights(ckpt: Path) -> str:
    """sha256 of a checkpoint's weights (its tensors in order; paths inside it differ by out=)."""
    sd = torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]
    h = hashlib.sha256()
    for k in sorted(sd):
        h.update(k.encode())
        h.update(sd[k].numpy().tobytes())
    return h.hexdigest()


def _ckpts(out: Path) -> list[str]:
    return sorted(p.name for p in (out / "checkpoints").iterdir())


@pytest.fixture(scope="module")
def solo(lanecost_runs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-step training run, alone on its out=."""
    out = tmp_path_factory.mktemp("solo") / "run"
    res = twopoint(out.parent, *_train(lanecost_runs, out))
    assert res.returncode == 0, res.stderr[-3000:]
    return out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "+misspelt=1"], "unknown key misspelt"),
        (["eval", "ckpt=x.ckpt", "+spilt=test"], "unknown key spilt; did you mean split?"),
        (["export", "ckpt=x.ckpt", "out=m.onnx", "+paths.root=1"], "unknown key paths.root"),
        (["train", "out=notes/run"], "notes is a file, not a directory"),
        (["eval", "ckpt=x.ckpt", "out=notes"], "out=notes: exists and is not a directory"),
        (["export", "ckpt=x.ckpt", "out=notes/m.onnx"], "notes is a file, not a directory"),
    ],
)
def test_train_eval_export_check_keys_and_out_before_work(
    lanecost_runs: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    """Case 6: a key nobody reads and an out= that is (under) a file end in one line."""
    (tmp_path / "notes").write_text("a file\n")
    res = twopoint(tmp_path, *args, f"data.dirs=[{lanecost_runs}]")
    assert message in error_line(res, args[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes"]


@pytest.mark.parametrize(
    "args",
    [["train", "data.dirs=[missing_runs]"], ["eval", "ckpt=missing.ckpt", "data.dirs=[x]"]],
)
def test_a_failed_train_or_eval_leaves_no_directory(tmp_path: Path, args: list[str]) -> None:
    """Case 11: the run directory Hydra would make (with .hydra/) is gone after the failure."""
    res = twopoint(tmp_path, *args, f"out={tmp_path / 'run'}", "threads=1")
    error_line(res, args[0])
    assert list(tmp_path.iterdir()) == []


def test_rerunning_train_into_a_finished_out(
    solo: Path, lanecost_runs: Path, tmp_path: Path
) -> None:
    """Case 7: refused without force; force=true starts over (no last-v1.ckpt beside an old
    last.ckpt); resuming from its last.ckpt goes on from that run."""
    out = tmp_path / "run"
    assert twopoint(tmp_path, *_train(lanecost_runs, out)).returncode == 0
    res = twopoint(tmp_path, *_train(lanecost_runs, out))
    assert "holds a finished train run; force=true replaces it" in error_line(res, "train")
    res = twopoint(tmp_path, *_train(lanecost_runs, out, "force=true", "seed=1"))
    assert res.returncode == 0, res.stderr[-3000:]
    assert "note: force=true: removed a finished train run" in res.stderr
    names = _ckpts(out)
    assert len(names) == 2 and "last.ckpt" in names and names[0].startswith("best-"), names
    assert _weights(out / "checkpoints" / "last.ckpt") != _weights(
        solo / "checkpoints" / "last.ckpt"
    )
    last = out / "checkpoints" / "last.ckpt"
    res = twopoint(
        tmp_path,
        *_train(lanecost_runs, out, f"ckpt_path={last}", "trainer.max_steps=4", "seed=1"),
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((out / "train_summary.json").read_text())["global_step"] == 4
    assert len(_ckpts(out)) == 2, _ckpts(out)


def test_a_second_train_job_on_one_out_is_refused_and_the_first_is_intact(
    solo: Path, lanecost_runs: Path, tmp_path: Path
) -> None:
    """Two train jobs on one out=: the second is refused in one line, the first trains the
    solo run's weights (sha256 equal)."""
    out = tmp_path / "run"
    first = start(_train(lanecost_runs, out), tmp_path)
    wait_for(lock_file(out), first)
    first.send_signal(signal.SIGSTOP)
    try:
        second = twopoint(tmp_path, *_train(lanecost_runs, out, "force=true"))
    finally:
        first.send_signal(signal.SIGCONT)
    assert f"out={out}: in use by twopoint train (pid {first.pid}" in error_line(second, "train")
    assert finish(first).rc == 0
    for name in _ckpts(solo):
        assert _weights(out / "checkpoints" / name) == _weights(solo / "checkpoints" / name)
    assert stray(tmp_path) == []


def _loadable(out: Path) -> None:
    for p in out.rglob("*.ckpt"):
        torch.load(p, map_location="cpu", weights_only=True)  # raises on a truncated file


def test_train_on_a_full_disk_leaves_no_truncated_checkpoint(
    lanecost_runs: Path, tmp_path: Path
) -> None:
    """Case 4: the disk fills at the first checkpoint: one line naming it; every *.ckpt left
    loads, no partial; a rerun with room finishes."""
    folder = tmp_path / "disk"
    out = folder / "run"
    got = full_disk(_train(lanecost_runs, out, "force=true"), folder, small=64 << 10)
    errors = [ln for ln in got.first.lines if ln.startswith("twopoint train: error: ")]
    assert got.first.rc == 2 and len(errors) == 1, got.first.lines
    assert f"{out}/checkpoints/" in errors[0] and ".ckpt: " in errors[0]
    assert "No space left on device" in errors[0] or "File too large" in errors[0]
    assert "Traceback" not in "\n".join(got.first.lines)
    assert not [f for f in got.left if ".partial" in f]
    assert got.second.rc == 0, got.second.lines[-5:]
    assert "run/checkpoints/last.ckpt" in got.files and "run/train_summary.json" in got.files


def test_train_stopped_by_sigterm_keeps_no_half_written_checkpoint(
    lanecost_runs: Path, tmp_path: Path
) -> None:
    """Case 9: SIGTERM at a random moment of training: exit 143, no traceback, every *.ckpt
    loads, no partial; a rerun (resuming what was kept) finishes."""
    out = tmp_path / "run"
    cmd = _train(lanecost_runs, out, "trainer.max_steps=40", "trainer.val_check_interval=4")
    delay = random.Random(9).uniform(0.5, 4.0)
    res = signal_after(cmd, tmp_path, signal.SIGTERM, delay, started=lock_file(out))
    if res.rc != 0:
        assert res.rc == 143, res.lines[-5:]
        assert "Traceback" not in "\n".join(res.lines)
        assert res.lines[-1].startswith("twopoint train: ")
    if out.exists():
        _loadable(out)
    assert stray(tmp_path) == []
    last = out / "checkpoints" / "last.ckpt"
    again = [f"ckpt_path={last}"] if last.exists() else ["force=true"]
    rerun = twopoint(tmp_path, *cmd, *again)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert json.loads((out / "train_summary.json").read_text())["global_step"] == 40


# --- bundle build ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bundle_inputs(solo: Path, sim_bag: Callable[..., Path]) -> dict[str, Path]:
    """The solo run's lane net as ONNX, and a bag with the camera's CameraInfo."""
    onnx = solo.parent / "lane.onnx"
    res = twopoint(
        solo.parent, "export", f"ckpt={solo / 'checkpoints' / 'last.ckpt'}", f"out={onnx}"
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return {"lanecost": onnx, "bag": sim_bag("solo", 4.0, 0)}


def _bundle(inputs: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return [
        "bundle",
        "build",
        f"lanecost={inputs['lanecost']}",
        f"bag={inputs['bag']}",
        f"out={out}",
        *extra,
    ]


def _files(bundle: Path) -> dict[str, str]:
    """sha256 of a bundle's files, the manifest's creation time and name (out='s) left out."""
    out = {}
    for p in sorted(bundle.iterdir()):
        data = p.read_bytes()
        if p.name == "manifest.json":
            m = json.loads(data)
            m.pop("created", None)
            m.pop("name", None)
            data = json.dumps(m, sort_keys=True).encode()
        out[p.name] = hashlib.sha256(data).hexdigest()
    return out


def test_bundle_build_faults(bundle_inputs: dict[str, Path], tmp_path: Path) -> None:
    """A second build on one out= is refused in one line and the first's bundle equals a solo
    build's; SIGTERM mid-build leaves the old bundle or none, never a partial; a full disk
    names the bundle and leaves nothing."""
    ref = tmp_path / "ref"
    assert twopoint(tmp_path, *_bundle(bundle_inputs, ref)).returncode == 0
    out = tmp_path / "b"
    first = start(_bundle(bundle_inputs, out), tmp_path)
    wait_for(lock_file(out), first)
    first.send_signal(signal.SIGSTOP)
    try:
        second = twopoint(tmp_path, *_bundle(bundle_inputs, out, "force=true"))
    finally:
        first.send_signal(signal.SIGCONT)
    assert "in use by twopoint bundle build" in error_line(second, "bundle build")
    assert finish(first).rc == 0
    assert _files(out) == _files(ref)

    delay = random.Random(5).uniform(0.0, 1.0)
    res = signal_after(
        _bundle(bundle_inputs, out, "force=true", "version=2"),
        tmp_path,
        signal.SIGTERM,
        delay,
        started=lock_file(out),
    )
    if res.rc != 0:
        assert res.rc == 143 and res.lines == ["twopoint bundle build: terminated by SIGTERM"]
        assert _files(out) == _files(ref)  # the old bundle, untouched
    assert stray(tmp_path) == []

    folder = tmp_path / "disk"
    got = full_disk(_bundle(bundle_inputs, folder / "b"), folder, small=16 << 10)
    assert got.first.rc == 2 and len(got.first.lines) == 1, got.first.lines
    line = got.first.lines[0]  # names the file being written when the disk filled
    assert "No space left on device" in line and f"{folder}/.b.partial/" in line, line
    assert got.left == []
    assert got.second.rc == 0, got.second.lines
