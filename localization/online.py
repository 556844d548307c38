"""Online estimator: iSAM2 with one update per state, IMU-rate prediction as /pose_estimate.

Feed it the messages of a bag (or of the simulated car) in time order with :meth:`add`; read the
current pose with :meth:`latest`. Before the car has moved ``sensors.gps.init_distance_m`` the estimator
buffers: it then takes roll and pitch from gravity (mean specific force), yaw and position from a 2D
fit of the wheel/gyro dead-reckoned path to the first GPS fixes, and replays the buffer.

Without wheel speeds (none buffered by then) that path has no length and the fit says nothing about
yaw (it used to start up to 90 deg off, and the online pass then rejected the fixes). The estimator
then takes yaw from the GPS course instead: the travel direction of the wheel contact point
``sensors.wheel.contact_p_m`` (the kinematic no-side-slip point, right at the low speed of a start),
from the antenna track corrected for the lever arm and the gyro-integrated yaw change, the car
driving forwards. Each state's wheel factor is replaced by the non-holonomic pseudo-measurement
(zero lateral and vertical velocity of ``sensors.wheel.nhc_p_m``), which keeps yaw observable from
the GPS track while driving. Wheel samples arriving after such a start are ignored.

Without GPS (``sensors.topics.gps=null``) the estimator dead-reckons on the IMU and the wheel or
odometry speed. It starts once the IMU has spanned ``GRAVITY_WINDOW_S``: the first state at the
first grid time at or after the first IMU sample, roll and pitch from gravity, position 0 and yaw 0
(tight priors: they define the output frame, origin at the first pose, x the initial heading,
z up); with ``sensors.imu.use_orientation`` the attitude and every state's yaw come from the IMU's
own orientation (the axes are then those of its reference frame). See :func:`output_frame`.
With ``sensors.wheel.yaw_rate_sigma_rps`` an Odometry twist's yaw rate also measures the gyro bias.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from twopoint.errors import TwopointError
from twopoint.localization.config import EstimatorConfig, LocalizeConfig, SensorsConfig
from twopoint.localization.graph import B, GraphModel, V, X, cross3
from twopoint.localization.gravity import gravity_in_base, roll_pitch
from twopoint.localization.measurements import (
    GpsSample,
    ImuSample,
    MessageParser,
    Sample,
    WheelSample,
)
from twopoint.localization.mounting import REST_GYRO_RPS, REST_SPEED_MPS

NS = 1e-9
# span (s) of the GPS chords the wheel-less start takes its yaw from: on six simulated 40 s starts
# (rest, then 1 m while turning up to 30 deg) 0.05 s chords left 0.2-2.7 deg, 0.5 s 0.0-1.2 deg
COURSE_CHORD_S = 0.5
# specific force averaged for the starting roll and pitch (s of IMU data)
GRAVITY_WINDOW_S = 1.0
# sigma of the first state's position (m) and yaw (rad) without GPS: they define the output frame
FRAME_SIGMA = 1e-3
# odometry this close to zero (speed m/s, yaw rate rad/s) on every sample of a state: standing still
# (encoders that do not turn read exactly 0); the state then gets the zero-angular-rate factor
STILL_MPS = 1e-3
STILL_RPS = 1e-3
# or: the odometry's mean |speed| over the trailing REST_S below mounting.REST_SPEED_MPS (and its
# mean |yaw rate|, when it has one, and every state's mean gyro over that time below REST_GYRO_RPS):
# wheel controllers that report a few mm/s at rest (the Husky bag: 0.003 m/s mean over 10.6 s)
REST_S = 1.0
STILL_GYRO_RPS = 0.01  # a still state's gyro is quiet: see OnlineEstimator._zero_rate


def output_frame(sensors: SensorsConfig) -> tuple[str, str]:
    """The output frame of a run with these sensors: (kind, description)."""
    if sensors.topics.gps is not None:
        return "enu", "local ENU (x east, y north, z up) about enu_origin_lla"
    if sensors.imu.use_orientation:
        return (
            "first_pose_imu_orientation",
            "origin at the first pose; axes those of the IMU's orientation reference "
            "(sensor_msgs/Imu.orientation through sensors.imu.base_rpy_imu_rad)",
        )
    return (
        "first_pose_initial_heading",
        "origin at the first pose; x the initial heading (horizontal), z up (gravity)",
    )


def _attitude_between(a: ImuSample, b: ImuSample, t_ns: int) -> np.ndarray | None:
    """The IMU orientation world_R_imu at ``t_ns`` between two samples (slerp), or None."""
    if a.orientation is None or b.orientation is None:
        return a.orientation if b.orientation is None else b.orientation
    if b.t_ns <= a.t_ns:
        return b.orientation
    f = float(np.clip((t_ns - a.t_ns) / (b.t_ns - a.t_ns), 0.0, 1.0))
    return gtsam.Rot3(a.orientation).slerp(f, gtsam.Rot3(b.orientation)).matrix()


@dataclass(frozen=True)
class EstimatedPose:
    """A pose estimate: time (ns), world_T_base 4x4 (ENU), world velocity of base_link (m/s)."""

    t_ns: int
    world_T_base: np.ndarray
    velocity_world: np.ndarray

    @property
    def velocity(self) -> np.ndarray:
        return self.velocity_world


@dataclass
class GpsRecord:
    """One valid fix and what the estimator did with it."""

    t_ns: int
    enu: np.ndarray
    sigma: np.ndarray
    k: int  # state it is attached to
    accepted: bool
    innovation_m: float = float("nan")


@dataclass
class StateRecord:
    """Per-state bookkeeping kept for the batch smoother and the outputs."""

    k: int
    t_ns: int
    omega_base: np.ndarray  # mean base_link angular velocity over the interval before t (rad/s)
    pose: gtsam.Pose3 | None = None  # filtered estimate: world_T_base
    velocity: np.ndarray | None = None  # world velocity (m/s)
    bias: gtsam.imuBias.ConstantBias | None = None
    wheel: np.ndarray | None = None  # body-frame velocity measurement (m/s)
    wheel_done: bool = False
    attitude: np.ndarray | None = None  # world_R_base from the IMU's orientation (when used)
    yaw_rate: float | None = None  # odometry yaw rate around t (rad/s, when used)
    omega_imu: np.ndarray | None = (
        None  # mean raw gyro over the interval before t (IMU frame, rad/s)
    )
    still: bool = False  # the odometry said standing still: zero-angular-rate factor


@dataclass
class OnlineLog:
    """What the estimator built, for the batch smoother and the reports."""

    states: list[StateRecord] = field(default_factory=list)
    imu_factors: list[gtsam.NonlinearFactor] = field(default_factory=list)
    priors: list[gtsam.NonlinearFactor] = field(default_factory=list)
    gps: list[GpsRecord] = field(default_factory=list)
    update_s: list[float] = field(default_factory=list)


def _fit_2d(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Rotation angle, 2x2 rotation and translation minimising |R src + t - dst|^2."""
    a0 = src - src.mean(axis=0)
    g0 = dst - dst.mean(axis=0)
    psi = math.atan2(
        float(np.sum(a0[:, 0] * g0[:, 1] - a0[:, 1] * g0[:, 0])), float(np.sum(a0 * g0))
    )
    rz = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
    return psi, rz, dst.mean(axis=0) - rz @ src.mean(axis=0)


def _course_yaw(ant: np.ndarray, yaw_gyro: np.ndarray, offset: np.ndarray, lag: int = 1) -> float:
    """Yaw offset (rad) between the world (ENU) and the gyro-integrated yaw, from the GPS course.

    ``ant`` (N, 2): antenna ENU positions (m) of successive fixes; ``yaw_gyro`` (N,): gyro-integrated
    yaw at their times (rad); ``offset`` (2,): antenna minus no-side-slip point, base_link (m). That
    point moves along base_link +x (driving forwards), so each chord of its track, rotated back by
    the gyro yaw at the chord's middle, points along the yaw offset (exactly so on an arc of constant
    curvature and speed): the sum of the chords, weighted by their length, gives it. Chords span
    ``lag`` fixes: the sum then telescopes (while the yaw holds) to the difference of the means of
    the last and the first ``lag`` fixes, noise / sqrt(lag). The point's track depends on the
    offset itself through the lever arm: a few fixed-point passes.
    """
    lag = int(np.clip(lag, 1, len(ant) - 1))
    back = np.exp(-0.5j * (yaw_gyro[lag:] + yaw_gyro[:-lag]))
    a = ant[:, 0] + 1j * ant[:, 1]
    lever = complex(offset[0], offset[1])
    psi = 0.0
    for i in range(4):
        c = a if i == 0 else a - np.exp(1j * (psi + yaw_gyro)) * lever
        psi = float(np.angle(np.sum((c[lag:] - c[:-lag]) * back)))
    return psi


def _sensors_and_estimator(
    cfg: LocalizeConfig | SensorsConfig | Any, estimator: EstimatorConfig | None
) -> tuple[SensorsConfig, EstimatorConfig]:
    if isinstance(cfg, SensorsConfig):
        return cfg, estimator or EstimatorConfig()
    return cfg.sensors, estimator or cfg.estimator


class OnlineEstimator:
    """Incremental GPS + IMU + wheel-speed fusion (iSAM2), states at ``estimator.rate_hz``."""

    def __init__(
        self,
        cfg: LocalizeConfig | SensorsConfig | Any = None,
        estimator: EstimatorConfig | None = None,
        record_predictions: bool = False,
        timing: bool = False,
    ) -> None:
        sensors, est = _sensors_and_estimator(
            cfg if cfg is not None else LocalizeConfig(), estimator
        )
        self.model = GraphModel(sensors, est)
        self.parser = MessageParser(sensors)
        self.log = OnlineLog()
        self.predictions: list[tuple[int, np.ndarray, np.ndarray]] = []  # (t_ns, 4x4, v_world)
        self._record = record_predictions
        self._timing = timing
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(est.isam_relinearize_threshold)
        params.relinearizeSkip = est.isam_relinearize_skip
        params.setFactorization(est.isam_factorization)
        # iSAM2 inside a fixed-lag window: bounded cost per update however long the drive
        self.smoother = gtsam.IncrementalFixedLagSmoother(est.lag_s, params)
        self.initialised = False
        self._buffer: list[Sample] = []
        self._wheels: deque[WheelSample] = deque()
        self._rest_candidate: StateRecord | None = None  # a still state waiting for its successor
        self._pending_gps: list[GpsRecord] = []
        self._pending_factors = gtsam.NonlinearFactorGraph()
        self._last_imu: ImuSample | None = None
        self._omega_sum = np.zeros(3)
        self._omega_imu_sum = np.zeros(3)
        self._omega_dt = 0.0
        self._last_accepted_ns: int | None = None
        self._rejecting_since_ns: int | None = None
        self._latest: EstimatedPose | None = None
        self._pub_t_ns: int | None = None
        self._no_wheels = False  # set at initialisation when no wheel speed was buffered
        self.has_gps = sensors.topics.gps is not None
        self._attitude_next: np.ndarray | None = None  # IMU orientation at the next state time
        self._nhc_p: np.ndarray | None = None  # no-side-slip point (base_link, m) of the NHC
        # current state (newest optimised) and its estimates
        self.k = -1
        self._nav: gtsam.NavState | None = None
        self._bias = gtsam.imuBias.ConstantBias()
        self._est: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # k -> (R, v) for GPS shifts
        self.pim: gtsam.PreintegratedCombinedMeasurements | None = None

    # ----- public API -------------------------------------------------------------------------
    def add(self, topic: str, t_ns: int, msg: Any) -> None:
        """Feed one message (ignored unless on a configured topic)."""
        sample = self.parser.parse(topic, t_ns, msg)
        if sample is not None:
            self.add_sample(sample)

    def add_sample(self, s: Sample) -> None:
        """Feed one parsed sample (time order)."""
        if not self.initialised:
            self._buffer.append(s)
            if isinstance(s, GpsSample):
                self._try_initialise()
            elif not self.has_gps and isinstance(s, ImuSample):
                self._try_initialise_without_gps()
            return
        if isinstance(s, ImuSample):
            self._on_imu(s)
        elif isinstance(s, WheelSample):
            if not self._no_wheels:  # an IMU + GPS start stays so
                self._wheels.append(s)
                self._finish_wheels(s.t_ns)
        else:
            self._on_gps(s)

    def latest(self) -> EstimatedPose | None:
        """IMU-rate prediction from the last optimised state, or None before initialisation."""
        if self._latest is None and self._pub_t_ns is not None:
            self._latest = self._predict(self._pub_t_ns)
        return self._latest

    @property
    def origin_lla(self) -> tuple[float, float, float] | None:
        return self.parser.origin_lla

    def estimate(self) -> gtsam.Values:
        """Every state's filtered estimate (pose, velocity, bias at the update that created it)."""
        values = gtsam.Values()
        for r in self.log.states:
            values.insert(X(r.k), r.pose)
            values.insert(V(r.k), r.velocity)
            values.insert(B(r.k), r.bias)
        return values

    def _update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        stamps = {
            key: self.model.state_time(gtsam.Symbol(key).index()) * NS for key in values.keys()
        }
        self.smoother.update(graph, values, stamps)

    # ----- initialisation ---------------------------------------------------------------------
    def _try_initialise(self) -> None:
        fixes = [s for s in self._buffer if isinstance(s, GpsSample)]
        if len(fixes) < 3:
            return
        d = np.hypot(*(fixes[-1].enu[:2] - fixes[0].enu[:2]))
        if d < self.model.sensors.gps.init_distance_m:
            return
        imus = [s for s in self._buffer if isinstance(s, ImuSample)]
        wheels = [s for s in self._buffer if isinstance(s, WheelSample)]
        if len(imus) < 2:
            return
        self._initialise(fixes, imus, wheels)

    def _gravity(
        self, imus: list[ImuSample], wheels: list[WheelSample], window_s: float
    ) -> np.ndarray:
        """Up axis times g in base_link over the first ``window_s`` of ``imus`` (gravity.py)."""
        m = self.model
        t_end = imus[0].t_ns + window_s * 1e9
        win = [s for s in imus if s.t_ns <= t_end]
        whl = [w for w in wheels if w.t_ns <= t_end + m.period_ns]
        return gravity_in_base(win, whl, m.base_R_imu, m.base_p_imu, m.contact_model)

    def _try_initialise_without_gps(self) -> None:
        """No GPS: start once the buffered IMU data span ``GRAVITY_WINDOW_S``."""
        imus = [s for s in self._buffer if isinstance(s, ImuSample)]
        if len(imus) < 2 or (imus[-1].t_ns - imus[0].t_ns) * NS < GRAVITY_WINDOW_S:
            return
        m = self.model
        imu = m.sensors.imu
        wheels = [s for s in self._buffer if isinstance(s, WheelSample)]
        k0 = -(-imus[0].t_ns // m.period_ns)  # the first grid time at or after the first sample
        t0 = m.state_time(k0)
        i0 = int(np.searchsorted([s.t_ns for s in imus], t0))  # imus[i0 - 1].t_ns <= t0
        before, after = imus[max(i0 - 1, 0)], imus[min(i0, len(imus) - 1)]
        u = self._gravity(imus, wheels, GRAVITY_WINDOW_S)
        roll, pitch = roll_pitch(u)
        yaw, yaw_sigma = 0.0, FRAME_SIGMA
        if imu.use_orientation:
            att = _attitude_between(before, after, t0)
            if att is None:
                raise TwopointError(
                    f"{m.sensors.topics.imu}: no orientation in the first {GRAVITY_WINDOW_S} s "
                    "(orientation_covariance[0] < 0); set sensors.imu.use_orientation=false"
                )
            r_m = gtsam.Rot3(m.base_attitude(att))
            yaw, yaw_sigma = r_m.yaw(), imu.orientation_yaw_sigma_rad
            if imu.orientation_tilt_sigma_rad > 0:
                roll, pitch = r_m.roll(), r_m.pitch()
        rot = gtsam.Rot3.Ypr(yaw, pitch, roll)
        pose = gtsam.Pose3(rot, np.zeros(3))
        omega0 = m.base_gyro(before.gyro)
        speed = 0.0
        if wheels:
            tw = np.array([w.t_ns for w in wheels], dtype=float)
            speed = float(np.interp(float(t0), tw, [w.speed_mps for w in wheels]))
        vel0 = rot.matrix() @ m.wheel_measurement(speed, omega0)
        est = m.estimator
        att_sigma = np.array([est.init_attitude_sigma_rad, est.init_attitude_sigma_rad, yaw_sigma])
        priors = self._priors(k0, pose, vel0, np.full(3, FRAME_SIGMA), att_sigma)
        self._start(k0, t0, pose, vel0, omega0, priors)

    def _initialise(
        self, fixes: list[GpsSample], imus: list[ImuSample], wheels: list[WheelSample]
    ) -> None:
        m = self.model
        t_first = fixes[0].t_ns
        # roll, pitch from gravity: mean specific force over the first second, motion removed
        u = self._gravity(imus, wheels, GRAVITY_WINDOW_S)
        roll, pitch = roll_pitch(u)
        # gyro-integrated yaw (0 at the first IMU sample) on the IMU time grid
        t_imu = np.array([s.t_ns for s in imus], dtype=np.int64)
        wz = np.array([(m.base_R_imu @ s.gyro)[2] for s in imus])
        dt = np.diff(t_imu) * NS
        yaw = np.r_[0.0, np.cumsum(0.5 * (wz[1:] + wz[:-1]) * dt)]
        tg = np.array([f.t_ns for f in fixes], dtype=np.int64)
        g = np.array([f.enu for f in fixes])
        # outliers first: a fix far from the running median of its neighbours is a jump
        gate = np.array([m.gate_m(f.sigma, 0.0) for f in fixes])
        med = np.array([np.median(g[max(0, i - 3) : i + 4, :2], axis=0) for i in range(len(g))])
        inl = np.linalg.norm(g[:, :2] - med, axis=1) <= gate
        if inl.sum() < 3:
            return
        gi = g[inl, :2]
        if np.hypot(*(gi[-1] - gi[0])) < m.sensors.gps.init_distance_m:
            return  # the distance came from an outlier: wait
        if not wheels:
            self._initialise_without_wheels(fixes, imus, inl, roll, pitch, t_imu, yaw)
            return
        # 2D wheel/gyro dead reckoning
        tw = np.array([w.t_ns for w in wheels], dtype=float)
        vw = np.array([w.speed_mps for w in wheels])
        speed = np.interp(t_imu.astype(float), tw, vw)
        vel = np.c_[speed * np.cos(yaw), speed * np.sin(yaw)]
        pos = np.vstack([np.zeros(2), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt[:, None], axis=0)])
        lever = m.lever[:2]

        def dr_at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            tf = t.astype(float)
            yw = np.interp(tf, t_imu.astype(float), yaw)
            p = np.c_[
                np.interp(tf, t_imu.astype(float), pos[:, 0]),
                np.interp(tf, t_imu.astype(float), pos[:, 1]),
            ]
            return p, yw

        p_dr, yaw_dr = dr_at(tg)
        c, s_ = np.cos(yaw_dr), np.sin(yaw_dr)
        ant = p_dr + np.c_[c * lever[0] - s_ * lever[1], s_ * lever[0] + c * lever[1]]
        for _ in range(3):  # fit, drop the fixes beyond the gate, refit
            psi, rz, trans = _fit_2d(ant[inl], g[inl, :2])
            res = np.linalg.norm(ant @ rz.T + trans - g[:, :2], axis=1)
            new_inl = res <= gate
            if new_inl.sum() < 3 or np.array_equal(new_inl, inl):
                break
            inl = new_inl
        fixes = [f for f, ok in zip(fixes, inl, strict=True) if ok]
        g = g[inl]
        # first state: the first grid time at or after the first fix
        k0 = -(-t_first // m.period_ns)
        t0 = m.state_time(k0)
        p_s, yaw_s = dr_at(np.array([t0]))
        yaw0 = psi + float(yaw_s[0])
        rot = gtsam.Rot3.Ypr(yaw0, pitch, roll)
        xy = rz @ p_s[0] + trans
        z = float(np.mean(g[:, 2])) - float((rot.matrix() @ m.lever)[2])
        pose = gtsam.Pose3(rot, np.array([xy[0], xy[1], z]))
        v0 = float(np.interp(float(t0), tw, vw))
        omega0 = m.base_gyro(imus[-1].gyro)
        vel0 = rot.matrix() @ m.wheel_measurement(v0, omega0)
        # the position comes from a fit to all the buffered fixes: sigma / sqrt(n), doubled
        shrink = 2.0 / math.sqrt(len(fixes))
        sig = np.maximum(np.mean([f.sigma for f in fixes], axis=0) * shrink, 0.01)
        self._start(k0, t0, pose, vel0, omega0, self._priors(k0, pose, vel0, sig))

    def _initialise_without_wheels(
        self,
        fixes: list[GpsSample],
        imus: list[ImuSample],
        inl: np.ndarray,
        roll: float,
        pitch: float,
        t_imu: np.ndarray,
        yaw_gyro: np.ndarray,
    ) -> None:
        """First state from IMU + GPS alone: yaw from the GPS course, position from the fixes.

        ``inl`` flags the fixes that passed the outlier test; ``yaw_gyro`` is the gyro-integrated
        yaw (rad) at the IMU stamps ``t_imu`` (ns); roll, pitch (rad) come from gravity. Every
        state then gets the non-holonomic factor instead of a wheel factor.
        """
        m = self.model
        w = m.sensors.wheel
        k0 = -(-fixes[0].t_ns // m.period_ns)  # the first grid time at or after the first fix
        t0 = m.state_time(k0)
        tg = np.array([f.t_ns for f in fixes], dtype=np.int64)[inl]
        g = np.array([f.enu for f in fixes])[inl]
        fixes = [f for f, ok in zip(fixes, inl, strict=True) if ok]
        ti = t_imu.astype(float)
        yaw_fix = np.interp(tg.astype(float), ti, yaw_gyro)
        lag = round(COURSE_CHORD_S / max(float(np.median(np.diff(tg))) * NS, 1e-3))
        psi = _course_yaw(g[:, :2], yaw_fix, (m.lever - m.contact_model.slow_p_m)[:2], lag)
        rot = gtsam.Rot3.Ypr(psi + float(np.interp(float(t0), ti, yaw_gyro)), pitch, roll)
        # base_link under each fix (horizontal lever arm), interpolated to t0; velocity: a straight
        # line through the fixes of the second around t0
        c, s_ = np.cos(psi + yaw_fix), np.sin(psi + yaw_fix)
        lx, ly = m.lever[0], m.lever[1]
        base = g[:, :2] - np.c_[c * lx - s_ * ly, s_ * lx + c * ly]
        tf = (tg - t0) * NS
        xy = [float(np.interp(0.0, tf, base[:, 0])), float(np.interp(0.0, tf, base[:, 1]))]
        z = float(np.mean(g[:, 2])) - float((rot.matrix() @ m.lever)[2])
        pose = gtsam.Pose3(rot, np.array([xy[0], xy[1], z]))
        near = np.abs(tf) <= 0.5
        vel0 = np.zeros(3)
        if near.sum() >= 3:
            vel0[:2] = np.polyfit(tf[near], base[near], 1)[0]
        omega0 = m.base_gyro(imus[int(np.clip(np.searchsorted(t_imu, t0), 0, len(imus) - 1))].gyro)
        sig = np.maximum(np.mean([f.sigma for f in fixes], axis=0), 0.01)  # about one fix's worth
        self._no_wheels = True
        if w.nhc_sigma_lateral_mps > 0:
            # the pseudo-measurement takes the wheel factor's place (the batch smoother rebuilds it
            # from StateRecord.wheel with these sigmas); infinite forward sigma: speed unconstrained
            self._nhc_p = np.asarray(w.nhc_p_m, dtype=float)
            vert = w.nhc_sigma_vertical_mps if w.nhc_sigma_vertical_mps > 0 else math.inf
            m.wheel_sigmas = np.array([math.inf, w.nhc_sigma_lateral_mps, vert])
        self._start(k0, t0, pose, vel0, omega0, self._priors(k0, pose, vel0, sig))

    def _priors(
        self,
        k0: int,
        pose: gtsam.Pose3,
        vel0: np.ndarray,
        position_sigma_m: np.ndarray,
        attitude_sigma_rad: np.ndarray | None = None,
    ) -> list[gtsam.NonlinearFactor]:
        """Priors on the first state: pose (attitude rad, position m), velocity (m/s), zero bias.

        ``attitude_sigma_rad`` (roll, pitch, yaw; body axes) defaults to the GPS start's.
        """
        m = self.model
        est = m.estimator
        if attitude_sigma_rad is None:
            attitude_sigma_rad = np.array(
                [
                    est.init_attitude_sigma_rad,
                    est.init_attitude_sigma_rad,
                    m.sensors.gps.init_yaw_sigma_rad,
                ]
            )
        pose_sigmas = np.r_[attitude_sigma_rad, position_sigma_m]
        imu = m.sensors.imu
        return [
            gtsam.PriorFactorPose3(X(k0), pose, gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas)),
            gtsam.PriorFactorVector(
                V(k0), vel0, gtsam.noiseModel.Isotropic.Sigma(3, est.init_velocity_sigma_mps)
            ),
            gtsam.PriorFactorConstantBias(
                B(k0),
                gtsam.imuBias.ConstantBias(),
                gtsam.noiseModel.Diagonal.Sigmas(
                    np.r_[[imu.accel_bias_prior_sigma] * 3, [imu.gyro_bias_prior_sigma] * 3]
                ),
            ),
        ]

    def _start(
        self,
        k0: int,
        t0: int,
        pose: gtsam.Pose3,
        vel0: np.ndarray,
        omega0: np.ndarray,
        priors: list[gtsam.NonlinearFactor],
    ) -> None:
        """Insert the first state with its priors and replay the buffer from ``t0`` (ns) on."""
        m = self.model
        rot = pose.rotation()
        self.log.priors = priors
        graph = gtsam.NonlinearFactorGraph()
        for f in priors:
            graph.add(f)
        values = gtsam.Values()
        values.insert(X(k0), pose)
        values.insert(V(k0), vel0)
        values.insert(B(k0), self._bias)
        self._update(graph, values)
        self.k = k0
        self._nav = gtsam.NavState(pose, vel0)
        self._est[k0] = (rot.matrix(), vel0)
        self.log.states.append(StateRecord(k0, t0, omega0, pose, vel0, self._bias))
        self.pim = gtsam.PreintegratedCombinedMeasurements(m.pim_params, self._bias)
        self.initialised = True
        # replay the buffer from the first state on
        buffered, self._buffer = self._buffer, []
        before = [s for s in buffered if isinstance(s, ImuSample) and s.t_ns <= t0]
        self._last_imu = (
            ImuSample(t0, before[-1].gyro, before[-1].accel, before[-1].orientation)
            if before
            else None
        )
        self._publish(t0)
        for s in buffered:
            if isinstance(s, WheelSample):
                if not self._no_wheels:
                    self._wheels.append(s)
            elif isinstance(s, ImuSample):
                if s.t_ns > t0:
                    self._on_imu(s)
            elif m.state_index(s.t_ns) >= k0:
                self._on_gps(s)
        self._finish_wheels(self._wheels[-1].t_ns if self._wheels else t0)

    # ----- IMU: integrate, close intervals, update --------------------------------------------
    def _on_imu(self, s: ImuSample) -> None:
        if self._last_imu is None:
            self._last_imu = s
            return
        prev = self._last_imu
        gyro = 0.5 * (prev.gyro + s.gyro)
        acc = 0.5 * (prev.accel + s.accel)
        if self.model.lever_imu is not None and s.t_ns > prev.t_ns:
            # the Euler term dw/dt x p, which GTSAM's body_P_sensor leaves in (it takes out
            # only the centripetal one): the gyro's change over the sample, so that over a
            # state interval it sums to the change of w (docs/localization.md)
            alpha = (s.gyro - prev.gyro) / ((s.t_ns - prev.t_ns) * NS)
            acc = acc - cross3(alpha, self.model.lever_imu)
        t = prev.t_ns
        while True:
            t_next = self.model.state_time(self.k + 1)
            end = min(s.t_ns, t_next)
            if end > t:
                dt = (end - t) * NS
                self.pim.integrateMeasurement(acc, gyro, dt)
                self._omega_sum += self.model.base_gyro(gyro) * dt
                self._omega_imu_sum += gyro * dt
                self._omega_dt += dt
            t = end
            if t < t_next:
                break
            self._attitude_next = _attitude_between(prev, s, t_next)
            self._close_state()
        self._last_imu = s
        self._publish(s.t_ns)

    def _predict(self, t_ns: int) -> EstimatedPose:
        nav = self.pim.predict(self._nav, self._bias) if self.pim.deltaTij() > 0 else self._nav
        return EstimatedPose(int(t_ns), nav.pose().matrix(), np.asarray(nav.velocity()))

    def _publish(self, t_ns: int) -> None:
        """A new prediction is due at ``t_ns`` (computed now when recorded, else on demand)."""
        self._pub_t_ns = int(t_ns)
        self._latest = None
        if self._record:
            self._latest = self._predict(t_ns)
            self.predictions.append(
                (int(t_ns), self._latest.world_T_base, self._latest.velocity_world)
            )

    def _close_state(self) -> None:
        """The IMU reached the next grid time: add the state, its IMU factor, and update iSAM2."""
        import time

        m = self.model
        k0, k1 = self.k, self.k + 1
        if self.pim.deltaTij() <= 0:
            raise RuntimeError("empty IMU interval")
        nav1 = self.pim.predict(self._nav, self._bias)
        factor = gtsam.CombinedImuFactor(X(k0), V(k0), X(k1), V(k1), B(k0), B(k1), self.pim)
        self.log.imu_factors.append(factor)
        omega = self._omega_sum / max(self._omega_dt, 1e-9)
        omega_imu = self._omega_imu_sum / max(self._omega_dt, 1e-9)
        self._omega_sum, self._omega_imu_sum, self._omega_dt = np.zeros(3), np.zeros(3), 0.0
        self.log.states.append(
            StateRecord(
                k1, m.state_time(k1), omega, nav1.pose(), np.asarray(nav1.velocity()), self._bias
            )
        )
        self.log.states[-1].omega_imu = omega_imu
        self.k = k1
        self._est[k1] = (nav1.pose().rotation().matrix(), np.asarray(nav1.velocity()))
        graph = self._pending_factors
        self._pending_factors = gtsam.NonlinearFactorGraph()
        graph.add(factor)
        self._flush_gps(graph)
        att, self._attitude_next = self._attitude_next, None
        if att is not None:
            self.log.states[-1].attitude = m.base_attitude(att)
            for f in m.orientation_factors(k1, self.log.states[-1].attitude):
                graph.add(f)
        values = gtsam.Values()
        values.insert(X(k1), nav1.pose())
        values.insert(V(k1), nav1.velocity())
        values.insert(B(k1), self._bias)
        t_start = time.perf_counter()
        self._update(graph, values)
        pose = self.smoother.calculateEstimatePose3(X(k1))
        vel = self.smoother.calculateEstimateVector(V(k1))
        self._bias = self.smoother.calculateEstimateConstantBias(B(k1))
        rec = self.log.states[-1]
        rec.pose, rec.velocity, rec.bias = pose, np.asarray(vel), self._bias
        if self._timing:
            self.log.update_s.append(time.perf_counter() - t_start)
        self._nav = gtsam.NavState(pose, vel)
        self._est[k1] = (pose.rotation().matrix(), np.asarray(vel))
        self._est.pop(k1 - 50, None)
        self.pim = gtsam.PreintegratedCombinedMeasurements(m.pim_params, self._bias)
        self._finish_wheels(self._wheels[-1].t_ns if self._wheels else m.state_time(k1))

    # ----- wheel speeds -----------------------------------------------------------------------
    def _finish_wheels(self, t_now_ns: int) -> None:
        """Turn the wheel samples around each state into its body-velocity factor when complete."""
        m = self.model
        if self._no_wheels:
            self._add_nonholonomic()
            return
        half = m.period_ns // 2
        max_gap = int(m.sensors.wheel.max_gap_s * 1e9)
        t_imu = self._last_imu.t_ns if self._last_imu is not None else t_now_ns
        horizon = max(t_now_ns, t_imu - max_gap)
        todo = [r for r in self.log.states[-60:] if not r.wheel_done]
        for r in todo:
            if r.t_ns + half > horizon:
                break
            r.wheel_done = True
            ws = [w for w in self._wheels if r.t_ns - half <= w.t_ns < r.t_ns + half]
            if len(ws) >= 2:
                speed = float(np.mean([w.speed_mps for w in ws]))
            else:
                before = [w for w in self._wheels if w.t_ns <= r.t_ns]
                after = [w for w in self._wheels if w.t_ns > r.t_ns]
                if before and after and after[0].t_ns - before[-1].t_ns <= 2 * max_gap:
                    a, b = before[-1], after[0]
                    f = (r.t_ns - a.t_ns) / (b.t_ns - a.t_ns)
                    speed = a.speed_mps + f * (b.speed_mps - a.speed_mps)
                elif ws:
                    speed = ws[0].speed_mps
                else:
                    continue
            r.wheel = m.wheel_measurement(speed, r.omega_base)
            self._pending_factors.add(m.wheel_factor(r.k, r.wheel))
            rates = [w.yaw_rate_rps for w in ws if math.isfinite(w.yaw_rate_rps)]
            first = r.k == self.log.states[0].k  # the first state has no gyro interval
            if rates and not first and m.sensors.wheel.yaw_rate_sigma_rps > 0:
                r.yaw_rate = float(np.mean(rates))
                self._pending_factors.add(m.yaw_rate_factor(r.k, r.omega_base, r.yaw_rate))
            if not first and m.sensors.imu.zero_rate_update:
                self._zero_rate(r, self._still(ws) or self._at_rest(r))
        # drop wheel samples no state needs any more
        keep_from = self.log.states[-1].t_ns - max(2 * max_gap, int(REST_S * 1e9)) - m.period_ns
        while len(self._wheels) > 2 and self._wheels[1].t_ns < keep_from:
            self._wheels.popleft()

    def _zero_rate(self, r: StateRecord, odometry_still: bool) -> None:
        """The zero-angular-rate and zero-velocity factors go on a state whose odometry says still
        and whose gyro is quiet (every axis's interval mean below STILL_GYRO_RPS or 4 of its
        sigmas) when the next state is so too: Hall-sensor wheels read 0 until their first tick
        while the car already turns (measured: a state at 0.046 rad/s with every wheel speed 0
        pulled the bias to it)."""
        m = self.model
        quiet = r.omega_imu is not None and bool(
            np.all(np.abs(r.omega_imu) < np.maximum(STILL_GYRO_RPS, 4 * m.zero_rate_sigmas_rps))
        )
        prev = self._rest_candidate
        if odometry_still and quiet:
            if prev is not None and prev.k == r.k - 1:
                prev.still = True
                self._pending_factors.add(m.zero_rate_factor(prev.k, prev.omega_imu))
                self._pending_factors.add(m.zero_velocity_factor(prev.k))
            self._rest_candidate = r
        else:
            self._rest_candidate = None

    def _at_rest(self, r: StateRecord) -> bool:
        """The trailing REST_S of odometry and gyro say the robot stands (see REST_S)."""
        m = self.model
        t_from = r.t_ns - int(REST_S * 1e9)
        ws = [w for w in self._wheels if t_from <= w.t_ns <= r.t_ns + m.period_ns // 2]
        if len(ws) < 2 or ws[0].t_ns - t_from > m.period_ns:
            return False
        if np.mean([abs(w.speed_mps) for w in ws]) >= REST_SPEED_MPS:
            return False
        rates = [abs(w.yaw_rate_rps) for w in ws if math.isfinite(w.yaw_rate_rps)]
        if rates and np.mean(rates) >= REST_GYRO_RPS:
            return False
        recent = [
            s for s in self.log.states[-int(REST_S * m.estimator.rate_hz) - 2 :] if s.t_ns >= t_from
        ]
        return bool(recent) and all(
            float(np.linalg.norm(s.omega_base)) < REST_GYRO_RPS for s in recent
        )

    @staticmethod
    def _still(ws: list[WheelSample]) -> bool:
        """The odometry says the robot stands still: >= 2 samples, every speed and yaw rate 0."""
        if len(ws) < 2:
            return False
        return all(
            abs(w.speed_mps) < STILL_MPS and abs(np.nan_to_num(w.yaw_rate_rps)) < STILL_RPS
            for w in ws
        )

    def _add_nonholonomic(self) -> None:
        """Without wheel speeds: zero lateral and vertical velocity of the no-side-slip point.

        A state's body velocity then is ``-omega x p`` across (p = ``sensors.wheel.nhc_p_m``); its
        forward row has infinite sigma, so the factor says nothing about the speed.
        """
        for r in self.log.states[-60:]:
            if r.wheel_done:
                continue
            r.wheel_done = True
            if self._nhc_p is None:  # sensors.wheel.nhc_sigma_lateral_mps <= 0: off
                continue
            r.wheel = -cross3(r.omega_base, self._nhc_p)
            self._pending_factors.add(self.model.wheel_factor(r.k, r.wheel))

    # ----- GPS ----------------------------------------------------------------------------------
    def _on_gps(self, s: GpsSample) -> None:
        m = self.model
        k = m.state_index(s.t_ns)
        pred = self.latest()
        innov = float("nan")
        accepted = True
        if pred is not None:
            rot = pred.world_T_base[:3, :3]
            ant = pred.world_T_base[:3, 3] + rot @ m.lever
            ant = ant + pred.velocity_world * (s.t_ns - pred.t_ns) * NS
            innov = float(np.hypot(*(s.enu[:2] - ant[:2])))
            since = (s.t_ns - self._last_accepted_ns) * NS if self._last_accepted_ns else 0.0
            accepted = innov <= m.gate_m(s.sigma, since)
            if not accepted:
                # a run of rejections longer than reacquire_s means the estimate is off, not the fixes
                if self._rejecting_since_ns is None:
                    self._rejecting_since_ns = s.t_ns
                elif (s.t_ns - self._rejecting_since_ns) * NS > m.sensors.gps.reacquire_s:
                    accepted = True
        rec = GpsRecord(s.t_ns, s.enu, s.sigma, k, accepted, innov)
        self.log.gps.append(rec)
        if accepted:
            self._rejecting_since_ns = None
            self._last_accepted_ns = s.t_ns
            self._pending_gps.append(rec)

    def _flush_gps(self, graph: gtsam.NonlinearFactorGraph) -> None:
        keep = []
        for rec in self._pending_gps:
            if rec.k > self.k:
                keep.append(rec)
                continue
            est = self._est.get(rec.k)
            if est is None:
                continue
            graph.add(self.model.gps_factor(rec.k, self.shifted_fix(rec, *est), rec.sigma))
        self._pending_gps = keep

    def shifted_fix(self, rec: GpsRecord, rot: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """The fix moved from its own time to its state's time with the estimated antenna velocity."""
        m = self.model
        omega = self._omega_at(rec.k)
        dt = (rec.t_ns - m.state_time(rec.k)) * NS
        return rec.enu - m.antenna_velocity(rot, vel, omega) * dt

    def _omega_at(self, k: int) -> np.ndarray:
        first = self.log.states[0].k
        i = k - first
        if 0 <= i < len(self.log.states):
            return self.log.states[i].omega_base
        return np.zeros(3)

    # ----- end of input -------------------------------------------------------------------------
    def finish(self) -> None:
        """Flush the wheel and GPS factors still waiting (end of a bag)."""
        if not self.initialised:
            return
        self._finish_wheels(2**62)
        graph = self._pending_factors
        self._pending_factors = gtsam.NonlinearFactorGraph()
        self._flush_gps(graph)
        if graph.size():
            self._update(graph, gtsam.Values())
