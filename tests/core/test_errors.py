"""One error boundary: config mistakes and unwritable outputs end as one line, exit 2.

Every case runs the CLI as a user would and checks: exit code 2, exactly one non-empty stderr line
``twopoint <command>: error: ...`` naming the key or path, no traceback, nothing written.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from cli_helpers import error_line, files_under, make_good_bag, twopoint

from twopoint.atomic import atomic_path, partial_path
from twopoint.bags import AtomicBagWriter


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_good_bag(tmp_path_factory)


# (command words and overrides, what the line must contain)
CONFIG_MISTAKES = [
    (["localize", "out=x"], "error: bag= is required"),
    (["localize", "bag=b.bag", "out=x", "foo=1"], "error: unknown key foo (see twopoint localize"),
    (["simulate", "laps=abc"], "error: laps=abc: not "),
    (["drive", "laps=0.5"], "error: laps=0.5: not an int"),
    (
        ["localize", "bag=b.bag", "out=x", "+estimator.progres=false"],
        "unknown key estimator.progres",
    ),
    (
        ["localize", "-m", "bag=b.bag", "out=x", "estimator.rate_hz=10,abc"],
        "estimator.rate_hz=abc: not",
    ),
    (["localize", "bag=b.bag", "out=x", "estimator.rate_hz=[1,"], "estimator.rate_hz=[1,"),
]


@pytest.mark.parametrize(
    ("args", "expected"), CONFIG_MISTAKES, ids=[" ".join(a) for a, _ in CONFIG_MISTAKES]
)
def test_config_mistake_is_one_line(args: list[str], expected: str, tmp_path: Path) -> None:
    command = args[0]
    line = error_line(twopoint(tmp_path, *args), command)
    assert expected in line
    assert files_under(tmp_path) == []


def test_cfg_job_shows_missing_values(tmp_path: Path) -> None:
    """--cfg job prints the config, ``???`` included, instead of refusing it."""
    res = twopoint(tmp_path, "localize", "--cfg", "job", "out=x")
    assert res.returncode == 0, res.stderr
    assert "bag: ???" in res.stdout
    assert "out: x" in res.stdout


def test_twopoint_error_of_a_command(tmp_path: Path) -> None:
    res = twopoint(tmp_path, "localize", f"bag={tmp_path / 'missing.bag'}", f"out={tmp_path}/est")
    line = error_line(res, "localize")
    assert f"{tmp_path / 'missing.bag'}: bag not found" in line
    assert files_under(tmp_path) == []


def test_output_under_proc(good_bag: Path, tmp_path: Path) -> None:
    """/proc refuses new entries even for root: the OSError is one line naming the path."""
    out = "/proc/twopoint_test/est"
    res = twopoint(
        tmp_path, "localize", f"bag={good_bag}", f"out={out}", "estimator.progress=false"
    )
    line = error_line(res, "localize")
    assert "/proc/twopoint_test" in line
    assert "No such file or directory" in line
    assert not Path("/proc/twopoint_test").exists()
    assert files_under(tmp_path) == []


def test_output_under_proc_bag_writer(tmp_path: Path) -> None:
    """The same for a command writing a bag (AtomicBagWriter)."""
    res = twopoint(
        tmp_path,
        "simulate",
        "scenario=solo",
        "duration_s=1",
        "camera.enabled=false",
        "progress=false",
        "out=/proc/twopoint_test/sim",
    )
    line = error_line(res, "simulate")
    assert "/proc/twopoint_test" in line
    assert files_under(tmp_path) == []


def _immutable(path: Path) -> None:
    """``chattr +i path``, or skip the test saying why it cannot be done here."""
    chattr = shutil.which("chattr")
    if chattr is None:
        pytest.skip("chattr is not installed: cannot make an immutable directory")
    res = subprocess.run([chattr, "+i", str(path)], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"chattr +i does not work on {path}: {res.stderr.strip()}")


def test_output_in_immutable_directory(good_bag: Path, tmp_path: Path) -> None:
    """An immutable directory refuses writes even for root: one line naming the output."""
    locked = tmp_path / "locked"
    locked.mkdir()
    _immutable(locked)
    try:
        res = twopoint(
            tmp_path, "localize", f"bag={good_bag}", f"out={locked}/est", "estimator.progress=false"
        )
        line = error_line(res, "localize")
        assert f"{locked}/est" in line
        assert ".partial" not in line
        assert "Operation not permitted" in line
        assert list(locked.iterdir()) == []
    finally:
        subprocess.run(["chattr", "-i", str(locked)], check=False)


def test_failed_rename_through_the_cli(good_bag: Path, tmp_path: Path) -> None:
    """An output whose name is a non-empty directory: the rename fails, no partial file stays."""
    (tmp_path / "est.tum").mkdir()
    (tmp_path / "est.tum" / "keep").write_text("x")
    res = twopoint(
        tmp_path, "localize", f"bag={good_bag}", f"out={tmp_path}/est", "estimator.progress=false"
    )
    line = error_line(res, "localize")
    assert f"{tmp_path}/est.tum" in line
    assert files_under(tmp_path) == [tmp_path / "est.tum" / "keep"]


def test_atomic_path_failed_rename_removes_the_partial(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "keep").write_text("x")
    with pytest.raises(OSError), atomic_path(target) as tmp:
        tmp.write_text("new")
    assert not partial_path(target).exists()
    assert (target / "keep").read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_bag_writer_failed_rename_removes_the_partial(tmp_path: Path) -> None:
    target = tmp_path / "x.bag"
    target.mkdir()
    (target / "keep").write_text("x")
    with pytest.raises(OSError), AtomicBagWriter(target, overwrite=True):
        pass
    assert not partial_path(target).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.bag"]
