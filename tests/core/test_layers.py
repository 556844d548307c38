"""The layers: car-side and vision packages never import the simulator; the core imports none of ours."""

from __future__ import annotations

import subprocess
import sys

CAR_SIDE = (
    "twopoint.localization",
    "twopoint.control",
    "twopoint.autolabel",
    "twopoint.models",
    "twopoint.deploy",
)


def _imported_after(packages: tuple[str, ...]) -> set[str]:
    """Every twopoint module in sys.modules after importing every module of ``packages``."""
    code = (
        "import importlib, pkgutil, sys\n"
        f"for name in {list(packages)!r}:\n"
        "    pkg = importlib.import_module(name)\n"
        "    for m in pkgutil.walk_packages(pkg.__path__, name + '.'):\n"
        "        importlib.import_module(m.name)\n"
        "print('\\n'.join(sorted(m for m in sys.modules if m.startswith('twopoint'))))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(r.stdout.split())


def test_car_side_packages_never_import_the_simulator() -> None:
    mods = _imported_after(CAR_SIDE)
    assert "twopoint.control.stack" in mods and "twopoint.localization.online" in mods
    assert sorted(m for m in mods if m.startswith(("twopoint.sim", "twopoint.experiments"))) == []


def test_the_core_imports_nothing_of_ours_but_itself() -> None:
    core = ("twopoint.track", "twopoint.camera", "twopoint.poses", "twopoint.images")
    code = (
        "import sys\n"
        f"for m in {list(core) + ['twopoint.autorally', 'twopoint.pursuit', 'twopoint.bags']!r}:\n"
        "    __import__(m)\n"
        "print('\\n'.join(m for m in sys.modules if m.startswith('twopoint.')))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    subpackages = {m.split(".")[1] for m in r.stdout.split()}
    assert subpackages & {"sim", "control", "localization", "experiments", "models"} == set()
