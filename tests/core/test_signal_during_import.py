"""A SIGTERM that lands while a module is being imported is raised after the import, not inside
it: raised inside, it can unwind through an extension's C++ (torch's start-up calls Python
through pybind11) and abort the process with exit -6 (CI, test_train_outputs case 9)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

SLOW_MODULE = """
import pathlib, time
here = pathlib.Path(__file__).parent
(here / "importing").touch()
time.sleep(1.5)  # the signal lands here
(here / "imported").touch()
"""

PROBE = """
import pathlib, sys, time
sys.path.insert(0, str(pathlib.Path(__file__).parent))
from twopoint import signals
signals.install()
try:
    import slow_module
    time.sleep(10)
    pathlib.Path("after").touch()
except signals.Terminated as exc:
    print("raised", exc)
    raise SystemExit(143)
"""


def test_a_sigterm_during_an_import_is_raised_when_the_import_ends(tmp_path: Path) -> None:
    (tmp_path / "slow_module.py").write_text(SLOW_MODULE)
    (tmp_path / "probe.py").write_text(PROBE)
    p = subprocess.Popen(
        [sys.executable, str(tmp_path / "probe.py")],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    t0 = time.monotonic()
    while not (tmp_path / "importing").exists() and p.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 143, out
    assert "raised terminated by SIGTERM" in out, out
    assert (tmp_path / "imported").exists(), "the import was cut short"
    assert not (tmp_path / "after").exists(), "the signal was not raised after the import"
