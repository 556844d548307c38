"""The CarRig API the closed-loop `drive` command uses: step -> the messages of that interval."""

from collections import Counter

import numpy as np
import pytest

from twopoint import autorally as ar
from twopoint.autorally import ChassisCommand
from twopoint.sim import sensors as S
from twopoint.sim.rig import CarRig, InitialState
from twopoint.sim.tracks import load_track
from twopoint.sim.vehicle import VehicleParams


@pytest.fixture()
def rig() -> CarRig:
    track = load_track("paper_oval")
    return CarRig(
        track,
        VehicleParams(),
        S.SensorConfig(),
        np.random.default_rng(5),
        InitialState.on_track(track, 10.0),
    )


def test_step_returns_each_interval_s_messages_in_time_order(rig: CarRig) -> None:
    msgs = []
    for k in range(80):  # 2 s of 40 Hz commands: 1 s braked, then throttle
        t_start = rig.t_ns
        cmd = ChassisCommand(0.1, 0.0 if k < 40 else 0.4, 1.0 if k < 40 else 0.0, sender="tpvdcm")
        out = rig.step(cmd, 0.025)
        assert out[0][0] == "/tpvdcm/chassisCommand" and out[0][1] == t_start
        assert all(t_start <= t < t_start + 25_000_000 for _, t, _ in out)
        assert [t for _, t, _ in out] == sorted(t for _, t, _ in out)
        msgs += out
    counts = Counter(topic for topic, _, _ in msgs)
    assert counts == {
        ar.TOPIC_IMU: 400,
        ar.TOPIC_GROUND_TRUTH: 400,
        ar.TOPIC_WHEELS: 140,
        ar.TOPIC_CHASSIS_STATE: 100,
        "/tpvdcm/chassisCommand": 80,
        ar.TOPIC_GPS: 40,
    }
    assert rig.t_ns == S.T0_NS + 2_000_000_000
    st = rig.state
    assert st.t_s == pytest.approx(2.0)
    assert 0.5 < st.vx_mps < 2.0  # it drove off after the braked second
    last_state = [m for topic, _, m in msgs if topic == ar.TOPIC_CHASSIS_STATE][-1]
    assert last_state.steeringCommander == "tpvdcm" and last_state.throttle == 0.4


def test_world_T_base_is_the_ground_truth_pose_and_history_interpolates(rig: CarRig) -> None:
    T0 = rig.world_T_base()
    t0 = rig.t_ns
    rig.step(ChassisCommand(0.0, 0.0, 1.0), 1.0)
    for _ in range(20):
        rig.step(ChassisCommand(-0.3, 0.5, 0.0), 0.025)
    T = rig.world_T_base()
    st = rig.state
    assert T[0, 3] == st.x_m and T[1, 3] == st.y_m and T[2, 3] == pytest.approx(0.095)
    assert np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(st.yaw_rad)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rig.world_T_base_at(rig.t_ns), T)
    mid = rig.world_T_base_at(rig.t_ns - 1_250_000)  # half an integration step back
    assert 0.0 < np.linalg.norm(mid[:2, 3] - T[:2, 3]) < 0.01
    assert np.linalg.norm(T[:2, 3] - T0[:2, 3]) > 0.1
    assert t0 < rig.t_ns
