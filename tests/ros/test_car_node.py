"""``twopoint ros car`` on a real roscore, fed by ``rosbag play --clock`` of a recorded run whose
camera starts late, carries undecodable frames and stops early; its commands taken with
``rosbag record``.

The lane net is a real onnxruntime session of a seeded random net (the faults are about timing,
not accuracy): before any frame the node brakes, it drives once frames arrive, it skips the
undecodable frames with one (throttled) warning, and it brakes fully within one control period
after the watchdog age of the last frame.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_helpers import error_line, twopoint
from ros_helpers import needs_ros

from twopoint.autorally import TOPIC_IMAGE_COMPRESSED, command_topic
from twopoint.bags import COMPRESSED_IMAGE, AtomicBagWriter, msg, read_messages, stamp_ns
from twopoint.camera import CameraModel
from twopoint.deploy.bundle import build_bundle
from twopoint.deploy.config import VehicleConfig
from twopoint.experiments.ros_procs import commands, start, stop, stop_recorder, wait_for_line
from twopoint.models.common.onnx_export import export_onnx
from twopoint.models.lanecost.module import LaneCostModule

pytestmark = needs_ros
FRAMES_FROM_S, BAD_AT_S, FRAMES_UNTIL_S = 2.0, 3.0, 5.0
SENDER = "tpvdcm"


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("nets")
    torch.manual_seed(0)
    export_onnx(LaneCostModule(net={"channels": 4, "depth": 3}).eval(), d / "lanecost.onnx")
    return build_bundle(
        d / "car", d / "lanecost.onnx", None, VehicleConfig(), CameraModel.autorally()
    )


@pytest.fixture(scope="module")
def faulty_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, int]:
    """A 7 s simulated run with frames only in [2, 5) s and three undecodable ones at 3 s;
    (bag, first frame's exposure ns, last frame's exposure ns)."""
    d = tmp_path_factory.mktemp("faulty")
    res = twopoint(
        d,
        "simulate",
        "world=ideal",
        "scenario=solo",
        "duration_s=7",
        "seed=0",
        f"out={d}",
        "progress=false",
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    src = d / "solo.bag"
    with open_all(src) as msgs:
        t0 = msgs[0].t_ns
        out = d / "faulty.bag"
        first = last = None
        bad = 0
        with AtomicBagWriter(out) as w:
            for m in msgs:
                body = m.msg
                if m.topic == TOPIC_IMAGE_COMPRESSED:
                    t_s = (m.t_ns - t0) * 1e-9
                    if not FRAMES_FROM_S <= t_s < FRAMES_UNTIL_S:
                        continue
                    if t_s >= BAD_AT_S and bad < 3:
                        bad += 1
                        body = msg(
                            COMPRESSED_IMAGE,
                            header=m.msg.header,
                            format=m.msg.format,
                            data=np.frombuffer(b"not a jpeg at all", np.uint8),
                        )
                    else:
                        e = stamp_ns(m.msg.header)
                        first, last = first or e, e
                w.write(m.topic, m.t_ns, body)
    assert first is not None and last is not None
    return out, first, last


class open_all:  # noqa: N801 - a context manager read like a function
    """Every message of a bag, as a list."""

    def __init__(self, bag: Path) -> None:
        from twopoint.bags import open_bag

        self.bag = bag
        with open_bag(bag) as r:
            self.topics = sorted({c.topic for c in r.connections})

    def __enter__(self) -> list:
        return list(read_messages(self.bag, self.topics))

    def __exit__(self, *exc: object) -> None:
        return None


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "twopoint.cli", *args]


def test_faults_over_ros(
    roscore, bundle: Path, faulty_bag: tuple[Path, int, int], tmp_path: Path
) -> None:
    bag, first_ns, last_ns = faulty_bag
    env = roscore.env()
    topic = command_topic(SENDER)
    subprocess.run(["rosparam", "set", "/use_sim_time", "true"], env=env, check=True)
    car = start(
        _cli("ros", "car", f"bundle={bundle}", "mode=lanecost", f"log={tmp_path / 'car.csv'}"),
        env,
        tmp_path / "car.log",
    )
    rec = None
    try:
        wait_for_line(tmp_path / "car.log", "twopoint car: ready", car)
        rec = start(
            ["rosbag", "record", "-O", str(tmp_path / "cmd.bag"), topic], env, tmp_path / "rec.log"
        )
        time.sleep(3.0)
        subprocess.run(
            ["rosbag", "play", "--clock", "-q", "-r", "0.5", "-d", "1", str(bag)],
            env=env,
            check=True,
            stdout=subprocess.DEVNULL,
            timeout=120,
        )
        time.sleep(1.0)
    finally:
        assert stop(car) == 0, (tmp_path / "car.log").read_text()
        if rec is not None:
            stop_recorder(rec, tmp_path / "cmd.bag")
    t, _, brake = commands(tmp_path / "cmd.bag", topic)
    assert len(t) > 150  # ~7 s at 40 Hz on the bag's clock
    assert np.all(np.diff(t) > 0)
    dt_ns, watchdog_ns = 25_000_000, round(VehicleConfig().runtime.watchdog_s * 1e9)
    # before any frame: braked
    assert np.all(brake[t < first_ns] == 1.0)
    # frames arrive: it drives (within half a second of the first one)
    assert np.any(brake[(t >= first_ns) & (t < first_ns + 500_000_000)] < 1.0)
    # after the undecodable frames it still drives
    bad_ns = first_ns + round((BAD_AT_S - FRAMES_FROM_S) * 1e9)
    assert np.any(brake[(t > bad_ns + 100_000_000) & (t < last_ns)] < 1.0)
    # the camera stops: full brake within one control period after the watchdog age, and stays
    assert np.all(brake[t >= last_ns + watchdog_ns + dt_ns] == 1.0)
    assert np.any(t >= last_ns + watchdog_ns + dt_ns)
    log = (tmp_path / "car.log").read_text()
    assert log.count("frame skipped") == 1, log  # three bad frames, one throttled warning
    assert "cannot decode" in log


def test_ros_car_without_master_is_one_error_line(bundle: Path) -> None:
    from twopoint.experiments.ros_procs import free_port

    res = subprocess.run(
        _cli("ros", "car", f"bundle={bundle}"),
        capture_output=True,
        text=True,
        timeout=120,
        env={**__import__("os").environ, "ROS_MASTER_URI": f"http://localhost:{free_port()}"},
    )
    assert "no ROS master at" in error_line(res, "ros car")
