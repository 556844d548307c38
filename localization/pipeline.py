"""Bag -> samples -> online pass (and batch smoothing) -> IMU-rate base_link trajectory.

The trajectory is in ENU with GPS; without GPS in the frame of :func:`online.output_frame`.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np
from tqdm import tqdm

from twopoint.bags import bag_topics, open_bag, read_messages
from twopoint.errors import TwopointError
from twopoint.localization import batch
from twopoint.localization.config import EstimatorConfig, SensorsConfig
from twopoint.localization.graph import B, V, X
from twopoint.localization.measurements import GpsSample, ImuSample, MessageParser, Sample
from twopoint.localization.mounting import Mounting, resolve_mounting
from twopoint.localization.noise import resolve_noise
from twopoint.localization.online import GRAVITY_WINDOW_S, NS, OnlineEstimator, output_frame
from twopoint.localization.residuals import residual_report
from twopoint.poses import Trajectory


@dataclass
class LocalizationResult:
    """The trajectory and the bookkeeping the JSON report holds."""

    mode: str
    trajectory: Trajectory
    origin_lla: tuple[float, float, float] | None  # None without GPS
    gps_used: int
    gps_rejected: int
    gps_no_fix: int
    gps_by_status: dict[int, int]
    gps_latency_ns: list[int]
    gps_before_first_state: int
    gps_withheld: int
    out_of_order: dict[str, int]
    outages: list[tuple[float, float]]  # [start_s, end_s] since the first IMU sample
    t_start_ns: int
    run_time_s: float
    states: int
    update_latency_s: list[float] = field(default_factory=list)
    withheld_fixes: list[GpsSample] = field(default_factory=list)
    estimator: OnlineEstimator | None = None
    frame: tuple[str, str] = ("enu", "")  # (kind, description), online.output_frame
    mounting: Mounting | None = None  # the IMU mounting used (config or estimated)
    sigmas: dict = field(
        default_factory=dict
    )  # noise.resolve_noise's report: which sigmas were used
    residuals: dict = field(default_factory=dict)  # residuals.residual_report
    warnings: list[str] = field(default_factory=list)


def read_samples(
    bag: str | Path, sensors: SensorsConfig, progress: bool = True
) -> tuple[list[Sample], MessageParser]:
    """All IMU, GPS and wheel samples of ``bag`` in stamp order, and the parser (counts, origin).

    A bag without wheel speeds (no ``sensors.topics.wheel`` topic, or no message on it) is refused
    unless ``sensors.wheel.optional``; then the estimator runs on IMU + GPS alone. Without GPS
    (``sensors.topics.gps=null``) the wheel or odometry topic is required whatever ``optional``
    says: it is what bounds the drift. A configured topic of another message type is refused.
    """
    parser = MessageParser(sensors)  # checks the topic names first
    topics = bag_topics(bag)
    t = sensors.topics
    wheel, key = parser.wheel_topic, f"sensors.topics.{parser.wheel_key}"
    missing = [name for name in (t.imu, t.gps) if name is not None and name not in topics]
    if not parser.has_gps and wheel not in topics:
        missing.append(wheel)
    if missing:
        have = ", ".join(f"{k} ({v})" for k, v in sorted(topics.items())) or "none"
        raise TwopointError(
            f"{bag}: missing topic(s) {', '.join(missing)} (sensors.topics); the bag has: {have}"
        )
    for name, typ in topics.items():
        parser.check_type(name, typ, f"{bag}: ")
    allow = "set sensors.wheel.optional=true to localise from IMU + GPS alone"
    if wheel not in topics and not sensors.wheel.optional:
        raise TwopointError(f"{bag}: no wheel topic {wheel} ({key}); {allow}")
    wanted = [name for name in (t.imu, t.gps, wheel) if name is not None and name in topics]
    with open_bag(bag) as reader:
        total = sum(c.msgcount for c in reader.connections if c.topic in wanted)
    samples: list[Sample] = []
    it = read_messages(bag, wanted)
    bar = tqdm(it, total=total, desc="read", unit="msg", disable=not progress, mininterval=1.0)
    for m in bar:
        s = parser.parse(m.topic, m.t_ns, m.msg)
        if s is not None:
            samples.append(s)
    samples.sort(key=lambda s: s.t_ns)
    if not any(isinstance(s, ImuSample) for s in samples):
        raise TwopointError(f"{bag}: no IMU messages on {t.imu}")
    if sensors.imu.use_orientation and parser.stats.imu_orientation == 0:
        raise TwopointError(
            f"{bag}: no IMU message on {t.imu} has an orientation (orientation_covariance[0] < 0); "
            "set sensors.imu.use_orientation=false"
        )
    if parser.has_gps and not any(isinstance(s, GpsSample) for s in samples):
        raise TwopointError(
            f"{bag}: no valid GPS fix on {t.gps} ({parser.stats.gps_no_fix} without fix)"
        )
    if parser.stats.wheel == 0:
        if not parser.has_gps:
            raise TwopointError(
                f"{bag}: no messages on {wheel} ({key}); without GPS (sensors.topics.gps=null) "
                "the odometry is what bounds the drift"
            )
        if not sensors.wheel.optional:
            raise TwopointError(f"{bag}: no messages on wheel topic {wheel}; {allow}")
        print(
            f"{bag}: no wheel speeds on {wheel}; localising from IMU + GPS alone "
            "(sensors.wheel.optional=true)",
            file=sys.stderr,
        )
    return samples, parser


def dense_from_states(
    est: OnlineEstimator, values: gtsam.Values, samples: list[Sample]
) -> Trajectory:
    """IMU-rate poses: each IMU sample predicted from the preceding state with its bias."""
    m = est.model
    ks = [s.k for s in est.log.states]
    k_first, k_last = ks[0], ks[-1]
    ts, poses, vels = [], [], []
    k = k_first
    nav = gtsam.NavState(values.atPose3(X(k)), values.atVector(V(k)))
    bias = values.atConstantBias(B(k))
    pim = gtsam.PreintegratedCombinedMeasurements(m.pim_params, bias)
    prev: ImuSample | None = None
    t_begin, t_end = m.state_time(k_first), m.state_time(k_last)
    for s in samples:
        if not isinstance(s, ImuSample) or s.t_ns < t_begin:
            if isinstance(s, ImuSample):
                prev = s
            continue
        if s.t_ns > t_end:
            break
        if prev is not None:
            gyro, acc = 0.5 * (prev.gyro + s.gyro), 0.5 * (prev.accel + s.accel)
            t = max(prev.t_ns, t_begin)
            while True:
                t_next = m.state_time(k + 1)
                end = min(s.t_ns, t_next)
                if end > t:
                    pim.integrateMeasurement(acc, gyro, (end - t) * NS)
                t = end
                if t < t_next or k + 1 > k_last:
                    break
                k += 1
                nav = gtsam.NavState(values.atPose3(X(k)), values.atVector(V(k)))
                bias = values.atConstantBias(B(k))
                pim = gtsam.PreintegratedCombinedMeasurements(m.pim_params, bias)
        prev = s
        out = pim.predict(nav, bias) if pim.deltaTij() > 0 else nav
        ts.append(s.t_ns)
        poses.append(out.pose().matrix())
        vels.append(np.asarray(out.velocity()))
    return Trajectory(np.array(ts, dtype=np.int64), np.array(poses), np.array(vels))


def _outages(
    t_used_ns: list[int], t_first_ns: int, t_last_ns: int, gap_s: float
) -> list[tuple[float, float]]:
    pts = [t_first_ns, *sorted(t_used_ns), t_last_ns]
    out = []
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        if (b - a) * NS > gap_s:
            out.append(((a - t_first_ns) * NS, (b - t_first_ns) * NS))
    return out


def withheld_fix_errors(res: LocalizationResult, lever_m: np.ndarray) -> dict[str, float] | None:
    """Horizontal distance (m) of the estimated antenna from each withheld fix: final, RMS, max."""
    fixes = res.withheld_fixes
    tr = res.trajectory
    if not fixes or len(tr) == 0:
        return None
    ant = tr.world_T_base[:, :3, 3] + tr.world_T_base[:, :3, :3] @ np.asarray(lever_m, dtype=float)
    t = tr.t_ns.astype(float)
    tf = np.array([f.t_ns for f in fixes], dtype=float)
    keep = (tf >= t[0]) & (tf <= t[-1])
    if not keep.any():
        return None
    enu = np.array([f.enu for f in fixes])[keep]
    ex = np.interp(tf[keep], t, ant[:, 0]) - enu[:, 0]
    ey = np.interp(tf[keep], t, ant[:, 1]) - enu[:, 1]
    d = np.hypot(ex, ey)
    return {
        "final_m": float(d[-1]),
        "rms_m": float(np.sqrt(np.mean(d**2))),
        "max_m": float(d.max()),
    }


def localize_samples(
    samples: list[Sample],
    parser: MessageParser,
    sensors: SensorsConfig,
    estimator: EstimatorConfig,
    mode: str = "batch",
    withhold_gps_after_s: float = -1.0,
    timing: bool = False,
) -> LocalizationResult:
    """Run the online estimator over the samples; in batch mode smooth the whole graph after it."""
    if mode not in ("batch", "online"):
        raise TwopointError(f"mode={mode}: expected batch or online")
    t_start = time.perf_counter()
    sensors, mounting = resolve_mounting(samples, sensors)
    sensors, sigmas = resolve_noise(samples, parser, sensors)
    parser.sensors = sensors
    est = OnlineEstimator(sensors, estimator, record_predictions=(mode == "online"), timing=timing)
    est.parser = parser
    t_first = samples[0].t_ns
    withheld: list[GpsSample] = []
    cut = t_first + int(withhold_gps_after_s * 1e9) if withhold_gps_after_s >= 0 else None
    bar = tqdm(samples, desc=mode, unit="msg", disable=not estimator.progress, mininterval=1.0)
    for s in bar:
        if cut is not None and isinstance(s, GpsSample) and s.t_ns > cut:
            withheld.append(s)
            continue
        est.add_sample(s)
    if not est.initialised and not est.has_gps:
        raise TwopointError(
            f"the IMU data span less than {GRAVITY_WINDOW_S} s; cannot start without GPS"
        )
    if not est.initialised:
        raise TwopointError(
            f"the car never moved {sensors.gps.init_distance_m} m with GPS "
            "(sensors.gps.init_distance_m); cannot fix the heading"
        )
    est.finish()
    if mode == "batch":
        values = batch.smooth(est)
        traj = dense_from_states(est, values, samples)
    else:
        values = est.estimate()
        p = est.predictions
        traj = Trajectory(
            np.array([q[0] for q in p], dtype=np.int64),
            np.array([q[1] for q in p]),
            np.array([q[2] for q in p]),
        )
    residuals, warnings = residual_report(est, values)
    k0 = est.log.states[0].k
    in_graph = [r for r in est.log.gps if r.k >= k0]
    used = [r.t_ns for r in in_graph if r.accepted]
    imu_t = [s.t_ns for s in samples if isinstance(s, ImuSample)]
    t0_ns = imu_t[0]
    outages = []  # without GPS none is expected, so none is reported
    if est.has_gps:
        outages = _outages(used, est.log.states[0].t_ns, imu_t[-1], sensors.gps.outage_s)
        shift = (est.log.states[0].t_ns - t0_ns) * NS
        outages = [(a + shift, b + shift) for a, b in outages]
    return LocalizationResult(
        mode=mode,
        trajectory=traj,
        origin_lla=tuple(parser.origin_lla) if est.has_gps else None,  # type: ignore[arg-type]
        gps_used=len(used),
        gps_rejected=sum(not r.accepted for r in in_graph),
        gps_no_fix=parser.stats.gps_no_fix,
        gps_by_status=dict(parser.stats.gps_by_status),
        gps_latency_ns=list(parser.stats.gps_latency_ns),
        gps_before_first_state=parser.stats.gps - len(withheld) - len(in_graph),
        gps_withheld=len(withheld),
        withheld_fixes=withheld,
        out_of_order=dict(parser.stats.out_of_order),
        outages=outages,
        t_start_ns=t0_ns,
        run_time_s=time.perf_counter() - t_start,
        states=len(est.log.states),
        update_latency_s=list(est.log.update_s),
        estimator=est,
        frame=output_frame(sensors),
        mounting=mounting,
        sigmas=sigmas,
        residuals=residuals,
        warnings=warnings,
    )
