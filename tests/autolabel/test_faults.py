"""Faults of autolabel, localize and compare (issue 22): a directory that is not ours, two jobs
on one out=, SIGINT/SIGTERM at random points, a full disk, late checks. Small real inputs: a 4 s
simulated bag, its ground-truth poses, the true centerline."""

from __future__ import annotations

import json
import random
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from autolabel_helpers import run_dir_files
from cli_helpers import error_line, twopoint
from fault_helpers import finish, full_disk, lock_file, signal_after, start, stray, wait_for

from twopoint.poses import read_ground_truth, write_tum
from twopoint.sim.tracks import paper_oval


@pytest.fixture(scope="module")
def small(
    sim_bag: Callable[..., Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Path]:
    """A 4 s camera bag, its ground-truth poses, the centerline, and a finished autolabel run
    of them (``ref``: what a solo job writes)."""
    bag = sim_bag("solo", 4.0, 0)
    d = tmp_path_factory.mktemp("faults")
    write_tum(d / "gt.tum", read_ground_truth(bag))
    paper_oval().to_csv(d / "oval.csv")
    inputs = {"bag": bag, "poses": d / "gt.tum", "centerline": d / "oval.csv", "dir": d}
    res = twopoint(d, *_autolabel(inputs, d / "ref"))
    assert res.returncode == 0, res.stderr
    inputs["ref"] = d / "ref"
    return inputs


def _autolabel(s: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return [
        "autolabel",
        f"bag={s['bag']}",
        f"poses={s['poses']}",
        f"centerline={s['centerline']}",
        f"out={out}",
        "stride=2",
        "progress=false",
        *extra,
    ]


def _same_run(a: Path, b: Path) -> bool:
    return run_dir_files(a, ignore_paths=True) == run_dir_files(b, ignore_paths=True)


@pytest.mark.parametrize("force", [False, True])
def test_autolabel_never_replaces_a_directory_it_did_not_make(
    small: dict[str, Path], tmp_path: Path, force: bool
) -> None:
    """Case 1: a user's directory as out= is refused, with and without force; the file stays."""
    home = tmp_path / "home"
    home.mkdir()
    (home / "notes.txt").write_text("mine")
    res = twopoint(tmp_path, *_autolabel(small, home, f"force={str(force).lower()}"))
    assert "not an autolabel run" in error_line(res, "autolabel")
    assert [p.name for p in home.iterdir()] == ["notes.txt"]
    assert (home / "notes.txt").read_text() == "mine"
    assert stray(tmp_path) == []


def test_a_second_autolabel_job_on_one_out_is_refused_and_the_first_is_intact(
    small: dict[str, Path], tmp_path: Path
) -> None:
    """Case 2: job 2 is refused in one line while job 1 runs; job 1's run equals a solo run's."""
    out = tmp_path / "run"
    first = start(_autolabel(small, out), tmp_path)
    wait_for(lock_file(out), first)
    first.send_signal(signal.SIGSTOP)  # job 1 is mid-way for as long as job 2 runs
    try:
        second = twopoint(tmp_path, *_autolabel(small, out, "force=true"))
    finally:
        first.send_signal(signal.SIGCONT)
    line = error_line(second, "autolabel")
    assert f"out={out}: in use by twopoint autolabel (pid {first.pid}" in line
    assert finish(first).rc == 0
    assert _same_run(out, small["ref"])  # sha256 of every file equal to the solo run's
    assert stray(tmp_path) == []


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_autolabel_stopped_by_a_signal_keeps_nothing_half_written_and_a_rerun_finishes(
    small: dict[str, Path], tmp_path: Path, signum: int
) -> None:
    """Case 9: SIGINT/SIGTERM at a random moment of the labelling: one line, 130/143, no
    traceback, no .partial; the rerun writes the solo run."""
    out = tmp_path / "run"
    delay = random.Random(int(signum)).uniform(0.0, 2.0)  # labelling takes ~2 s
    res = signal_after(_autolabel(small, out), tmp_path, signum, delay, started=lock_file(out))
    if res.rc != 0:  # it was stopped (not finished first)
        name = signal.Signals(signum).name
        assert res.rc == 128 + signum
        assert len(res.lines) == 1 and res.lines[0].startswith("twopoint autolabel: ")
        assert res.lines[0].endswith(f"by {name}")
        assert not out.exists()
    assert stray(tmp_path) == []
    rerun = twopoint(tmp_path, *_autolabel(small, out))
    assert rerun.returncode == 0, rerun.stderr
    assert _same_run(out, small["ref"])


def test_autolabel_on_a_full_disk_names_the_path_keeps_nothing_and_a_rerun_finishes(
    small: dict[str, Path], tmp_path: Path
) -> None:
    """Case 4/10: the disk fills while frames are written: one line naming out=, nothing left."""
    folder = tmp_path / "disk"
    out = folder / "run"
    got = full_disk(_autolabel(small, out), folder, small=1 << 20)
    assert got.first.rc == 2 and len(got.first.lines) == 1, got.first.lines
    line = got.first.lines[0]
    assert line.startswith(f"twopoint autolabel: error: {out}")
    assert "No space left on device" in line or "File too large" in line
    assert ".partial" not in line
    assert got.left == []  # no partial directory, no lock, nothing under the final name
    assert got.second.rc == 0, got.second.lines
    assert {"run/manifest.json", "run/boxes.json"} <= set(got.files)
    ref = run_dir_files(small["ref"])
    assert {f"run/{k}": v for k, v in ref.items() if k.startswith("frames/")} == {
        k: v for k, v in got.files.items() if k.startswith("run/frames/")
    }


def _localize(bag: Path, out: Path, *extra: str) -> list[str]:
    return [
        "localize",
        f"bag={bag}",
        f"out={out}",
        "mode=batch",
        "estimator.progress=false",
        *extra,
    ]


def _three(stem: Path) -> list[bool]:
    return [stem.with_name(stem.name + s).exists() for s in (".tum", ".json", ".bag")]


def test_localize_on_a_full_disk_writes_its_three_files_together_or_not_at_all(
    small: dict[str, Path], tmp_path: Path
) -> None:
    """Case 4: with room for the .tum but not the .bag, none of the three is left."""
    folder = tmp_path / "disk"
    got = full_disk(_localize(small["bag"], folder / "est"), folder, small=96 << 10)
    assert got.first.rc == 2 and len(got.first.lines) == 1, got.first.lines
    assert "No space left on device" in got.first.lines[0] or "File too large" in got.first.lines[0]
    assert str(folder) in got.first.lines[0]
    assert got.left == []
    assert got.second.rc == 0, got.second.lines
    assert sorted(got.files) == ["est.bag", "est.json", "est.tum"]


def test_localize_stopped_by_sigterm_leaves_all_three_files_or_none(
    small: dict[str, Path], tmp_path: Path
) -> None:
    """Case 9: SIGTERM at a random moment: 143 and one line, never a .tum without .json/.bag."""
    stem = tmp_path / "est"
    delay = random.Random(22).uniform(0.0, 2.0)  # the fusion takes ~2 s
    res = signal_after(
        _localize(small["bag"], stem), tmp_path, signal.SIGTERM, delay, started=lock_file(stem)
    )
    assert _three(stem) in ([True] * 3, [False] * 3)
    if res.rc != 0:
        assert res.rc == 143 and res.lines == ["twopoint localize: terminated by SIGTERM"]
        assert _three(stem) == [False] * 3
    assert stray(tmp_path) == []
    rerun = twopoint(tmp_path, *_localize(small["bag"], stem, "overwrite=true"))
    assert rerun.returncode == 0, rerun.stderr
    assert _three(stem) == [True] * 3


def test_localize_checks_out_before_the_fusion(tmp_path: Path) -> None:
    """Case 11: an out= it cannot write (under a file) is refused before the bag is read (this
    bag would be refused too, but only once read)."""
    (tmp_path / "notes").write_text("a file, not a directory\n")
    bad_bag = tmp_path / "broken.bag"
    bad_bag.write_bytes(b"not a bag")
    res = twopoint(tmp_path, *_localize(bad_bag, tmp_path / "notes" / "est"))
    assert f"{tmp_path / 'notes'} is a file, not a directory" in error_line(res, "localize")


def test_compare_checks_b_before_loading_a(small: dict[str, Path], tmp_path: Path) -> None:
    """Case 11: b= that is not a run is refused before a= is read (a= here would fail later)."""
    a = tmp_path / "a"
    a.mkdir()
    (a / "manifest.json").write_text(json.dumps({"format": "twopoint-autolabel/1"}))
    (a / "boxes.json").write_text("{ broken")
    res = twopoint(tmp_path, "autolabel", "compare", f"a={a}", f"b={tmp_path / 'nothing'}")
    assert f"b={tmp_path / 'nothing'}: not a finished autolabel run" in error_line(
        res, "autolabel compare"
    )
