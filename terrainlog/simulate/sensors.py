"""The signal model: what every sensor of a synthetic robot reads, sample by sample.

Contact. While a leg stands, its foot presses a Kelvin-Voigt ground (stiffness k, damping
c). The leg is compliant too (stiffness k_leg in series), so at touchdown the foot takes at
once the fraction k / (k + k_leg) of its load and the rest as the ground settles with the
retardation time c / k: rigid ground loads in one sample, mud over a fifth of a second, and
the foot sinks by load / k. The robot's weight is shared among the standing legs in
proportion to how loaded each one is, so the normal forces always sum to m g (impacts
aside). A leg unloads over the last 15 ms before lift-off. The lower leg (mass m_leg) hits
the ground at the touchdown speed v0: the impulse m_leg v0 spreads over sqrt(m_leg / k),
and the leg then rings at sqrt(k / m_leg) with damping ratio c / (2 sqrt(k m_leg)). All
impacts are averaged over the sample period, as an anti-aliased sensor would see them.
Tangential forces brake in the first half of a stance and push in the second, limited by
the friction cone: on ice the feet slip. The centre of pressure rolls from heel to toe, less
so on soft ground, which spreads the load over the six taxels of the pad more evenly.

Leg accelerometers. Each sits on the foot below a passive, spring-loaded ankle. Its x-axis
lies in the plane of knee flexion: unloaded it rests tilted by +14 degrees, the knee flexion
of the swing tilts it further, and load turns the ankle back by up to 45 degrees, so x reads
a clearly positive gravity projection through swing and a negative one through stance, with
a negative impact spike at touchdown. y reads the swing's acceleration along its path, z the
projection along the leg, the lift of the swing and the impacts.

Joints, body IMU. Joint angles follow the gait (coxa sweep, femur lift, knee flexion, plus
the sinkage); velocities are backward differences of the angle, as a servo reports them;
torques come from the foot forces through fixed lever arms plus the leg's weight and
inertia; motor current is torque / K_t plus friction. The body IMU measures the sum of the
ground forces divided by the mass (Newton), rotated into the body frame, whose roll and
pitch rock with the gait and whose heading wanders slowly.

Noise. `noise` scales everything random at the sample level: sensor noise and biases, the
ground's vibration under a standing foot (its `roughness`) and stick-slip. With noise 0 the
signals are exact functions of the gait and the terrain. The gait's slow frequency wander
and the stride-to-stride spread of touchdown speed and load stay, drawn from the seed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from terrainlog.simulate.gait import Gait, Robot
from terrainlog.simulate.terrains import TerrainLayout

__all__ = ["GRAVITY", "PathIntegrator", "Scenario", "Signals"]

Array = npt.NDArray[np.float64]
# Makes the terrain layout once the path length (m) is known.
TerrainLayoutFactory = Callable[[float, np.random.Generator], TerrainLayout]
GRAVITY = 9.80665
TAXELS = 6
TAXEL_ANGLES = np.arange(TAXELS) * (2 * np.pi / TAXELS)

# Sensor noise at noise = 1 (standard deviations).
SIGMA = {
    "force": 0.2,  # N
    "torque": 0.004,  # N*m
    "taxel": 0.05,  # N
    "leg_accel": 0.12,  # m/s^2
    "imu_accel": 0.04,  # m/s^2
    "imu_gyro": 0.004,  # rad/s
    "orientation": 0.002,  # rad
    "joint_position": 0.0015,  # rad (12-bit encoder)
    "joint_velocity": 0.03,  # rad/s
    "joint_effort": 0.02,  # N*m
    "joint_current": 0.01,  # A
}

ANKLE_REST = np.radians(14.0)  # accelerometer x tilt of an unloaded foot
ANKLE_RANGE = np.radians(45.0)  # how far a load turns the ankle back (saturating)
KNEE_FLEX = 0.5  # rad, extra knee flexion at mid-swing
FEMUR_LIFT = 0.35  # rad
UNLOAD_S = 0.015  # a leg unloads over this before lift-off
TORQUE_CONSTANT = 1.2  # N*m/A, motor and gearbox


@dataclass(frozen=True)
class Scenario:
    """Everything drawn once for a log: the gait, the ground and the per-stance spread."""

    robot: Robot
    gait: Gait
    layout: TerrainLayout
    rate_hz: float
    noise: float
    stride_m: float  # body travel per gait cycle
    touchdown_speed: Array  # (legs, cycles), m/s
    load_scale: Array  # (legs, cycles)
    stance_patch: npt.NDArray[np.int64]  # (legs, cycles): the patch each stance stands on
    yaw_amplitude: Array
    yaw_frequency: Array
    yaw_phase: Array
    accel_bias: Array  # (legs, 3), m/s^2 at noise 1
    taxel_gain: Array  # (legs, taxels), relative error at noise 1
    gyro_bias: Array  # (3,), rad/s at noise 1
    odom_scale: float  # relative speed error of the leg odometry at noise 1
    odom_yaw_rate: float  # rad/s heading drift of the leg odometry at noise 1

    @classmethod
    def build(
        cls,
        robot: Robot,
        *,
        duration_s: float,
        rate_hz: float,
        gait_hz: float,
        duty: float,
        speed_mps: float,
        layout_of: TerrainLayoutFactory,
        noise: float,
        seed: int,
    ) -> Scenario:
        def rng(stream: int) -> np.random.Generator:
            return np.random.default_rng(np.random.SeedSequence([seed, stream]))

        gait = Gait.drawn(gait_hz, duty, rng(1))
        stride = speed_mps / gait_hz
        cycles = int(np.ceil(float(gait.phase(np.array([duration_s]))[0]))) + 3
        hip_x = np.array([leg.hip_x for leg in robot.legs])
        offsets = np.array([leg.offset for leg in robot.legs])
        length = stride * (cycles + 1) + float(hip_x.max())
        layout = layout_of(length, rng(2))
        legs = len(robot.legs)
        draw = rng(3)
        touchdown = np.arange(cycles)[None, :] - offsets[:, None]
        foot_at = stride * touchdown + hip_x[:, None] + stride * duty / 2
        yaw = rng(4)
        biases = rng(5)
        return cls(
            robot=robot,
            gait=gait,
            layout=layout,
            rate_hz=rate_hz,
            noise=noise,
            stride_m=stride,
            touchdown_speed=robot.touchdown_speed
            * np.clip(1 + 0.15 * draw.standard_normal((legs, cycles)), 0.5, 1.5),
            load_scale=np.clip(1 + 0.05 * draw.standard_normal((legs, cycles)), 0.85, 1.15),
            stance_patch=layout.patch_at(foot_at),
            yaw_amplitude=np.array([0.25, 0.08]),
            yaw_frequency=np.array([1 / 90, 1 / 35]),
            yaw_phase=yaw.uniform(0, 2 * np.pi, 2),
            accel_bias=biases.normal(0, 0.05, (legs, 3)),
            taxel_gain=biases.normal(0, 0.03, (legs, TAXELS)),
            gyro_bias=biases.normal(0, 0.002, 3),
            odom_scale=float(biases.normal(0, 0.03)),
            odom_yaw_rate=float(biases.normal(0, 0.002)),
        )

    @property
    def cycles(self) -> int:
        return int(self.stance_patch.shape[1])

    def times(self, first: int, count: int) -> Array:
        return (first + np.arange(count, dtype=np.float64)) / self.rate_hz

    def yaw(self, t: Array) -> tuple[Array, Array]:
        """Heading (rad, 0 = east, starting at 0) and its rate at times t."""
        arg = np.multiply.outer(t, 2 * np.pi * self.yaw_frequency) + self.yaw_phase
        yaw = np.sin(arg) @ self.yaw_amplitude - float(np.sin(self.yaw_phase) @ self.yaw_amplitude)
        rate = np.cos(arg) @ (self.yaw_amplitude * 2 * np.pi * self.yaw_frequency)
        return yaw, rate

    def speed(self, t: Array) -> Array:
        """Forward speed of the body (m/s)."""
        return self.stride_m * self.gait.rate(t)

    def signals(self, first: int, count: int, rng: np.random.Generator) -> Signals:
        """Samples first .. first+count of every sensor; `rng` draws this chunk's noise."""
        return _Model(self, first, count, rng).run()


@dataclass
class Signals:
    """One chunk of samples. Per-leg arrays are (samples, legs, ...)."""

    t: Array  # s since the start of the log
    stance: npt.NDArray[np.bool_]  # (n, legs)
    body_patch: npt.NDArray[np.int64]  # (n,): the patch under the body centre
    stance_patch: npt.NDArray[np.int64]  # (n, legs): the patch of each leg's current cycle
    leg_accel: Array  # (n, legs, 3)
    force: Array  # (n, legs, 3)
    torque: Array  # (n, legs, 3)
    taxel_normal: Array  # (n, legs, 6)
    taxel_shear: Array  # (n, legs)
    joint_position: Array  # (n, legs * joints)
    joint_velocity: Array
    joint_effort: Array
    joint_current: Array
    imu_accel: Array  # (n, 3)
    imu_gyro: Array  # (n, 3)
    imu_orientation: Array  # (n, 4): x, y, z, w
    roll: Array
    pitch: Array
    yaw: Array
    yaw_rate: Array
    speed: Array  # forward speed (m/s)
    heave: Array  # body height change (m), the sinkage


def _smooth_g(x: Array) -> Array:
    """Share of a unit impulse delivered by time x (in impact time scales): a gamma(2) pulse."""
    return np.asarray(1.0 - (1.0 + x) * np.exp(-x), dtype=np.float64)


def quaternion(roll: Array, pitch: Array, yaw: Array) -> Array:
    """(x, y, z, w) of the rotation yaw * pitch * roll (ZYX)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


class _Model:
    """The computation of one chunk (see the module docstring for the physics)."""

    def __init__(self, sc: Scenario, first: int, count: int, rng: np.random.Generator) -> None:
        self.sc = sc
        self.first = first
        self.count = count
        self.rng = rng
        self.noise = sc.noise

    def gauss(self, sigma: float | Array, shape: tuple[int, ...]) -> Array:
        if self.noise == 0:
            return np.zeros(shape)
        scale = np.asarray(sigma, dtype=np.float64) * self.noise
        return np.asarray(self.rng.standard_normal(shape) * scale, dtype=np.float64)

    def run(self) -> Signals:
        sc, robot = self.sc, self.sc.robot
        dt = 1.0 / sc.rate_hz
        # Two samples before the chunk feed the backward differences of the joint angles.
        t_all = sc.times(self.first - 2, self.count + 2)
        contact = self.contact(t_all, dt)
        joints = self.joints(t_all, contact)
        n = self.count
        keep = slice(2, None)
        c = {k: v[keep] for k, v in contact.items()}
        t = t_all[keep]
        legs = len(robot.legs)
        stance = c["stance"].astype(bool)

        # Foot force-torque and taxels.
        force = np.stack([c["fx"], c["fy"], c["fz"]], axis=-1)
        h = robot.sensor_height_m
        cx, cy = c["cop_x"], c["cop_y"]
        torque = np.stack(
            [
                cy * c["fz"] + h * c["fy"],
                -h * c["fx"] - cx * c["fz"],
                cx * c["fy"] - cy * c["fx"],
            ],
            axis=-1,
        )
        spread = 1.6 * (1 - 0.6 * c["softness"])
        r = robot.pad_radius_m
        weights = np.maximum(
            0.0,
            1.0
            + spread[..., None]
            * (cx[..., None] * np.cos(TAXEL_ANGLES) + cy[..., None] * np.sin(TAXEL_ANGLES))
            / r,
        )
        taxel_normal = c["fz"][..., None] * weights / weights.sum(axis=-1, keepdims=True)
        taxel_shear = np.hypot(c["fx"], c["fy"])

        # Leg accelerometers.
        side = np.array([leg.side for leg in robot.legs])[None, :]
        w = c["swing_w"]
        swing = ~stance
        nominal = robot.mass_kg * GRAVITY / (legs * sc.gait.duty)
        load = np.maximum(c["fz"], 0.0)
        ankle = ANKLE_RANGE * load / (load + 0.4 * nominal)
        tilt = ANKLE_REST + np.where(swing, np.radians(30.0) * np.sin(np.pi * w), 0.0) - ankle
        t_sw = c["swing_s"]
        lift = 0.25 * robot.tibia_m
        ax = GRAVITY * np.sin(tilt) - 0.1 * c["impact_accel"] - 0.1 * c["ring"]
        ay = (
            np.where(swing, 0.7 * sc.stride_m * 2 * np.pi * np.sin(2 * np.pi * w) / t_sw**2, 0.0)
            + side * GRAVITY * np.sin(np.radians(3.0))
            + 0.1 * side * c["impact_accel"]
        )
        az = (
            GRAVITY * np.cos(tilt)
            + np.where(swing, lift * 2 * np.pi**2 * np.cos(2 * np.pi * w) / t_sw**2, 0.0)
            + c["impact_accel"]
            + c["ring"]
        )
        leg_accel = np.stack([ax, ay, az], axis=-1)
        if self.noise:
            vibration = np.where(stance, c["roughness"], 0.0)[..., None] * np.array([1, 0.7, 1])
            vibration = vibration + np.where(c["slip"], 0.8, 0.0)[..., None]
            leg_accel += self.gauss(1.0, (n, legs, 3)) * vibration
            leg_accel += self.gauss(SIGMA["leg_accel"], (n, legs, 3))
            leg_accel += sc.accel_bias[None] * self.noise
            force += self.gauss(SIGMA["force"], (n, legs, 3))
            torque += self.gauss(SIGMA["torque"], (n, legs, 3))
            taxel_normal = taxel_normal * (1 + sc.taxel_gain[None] * self.noise)
            taxel_normal += self.gauss(SIGMA["taxel"], (n, legs, TAXELS))
            taxel_shear = taxel_shear + self.gauss(SIGMA["taxel"], (n, legs))

        # Body: attitude rocks with the gait, heading wanders, the IMU measures sum(F) / m.
        phase = sc.gait.phase(t)
        rate = sc.gait.rate(t)
        roll = 0.012 * np.sin(2 * np.pi * phase)
        pitch = 0.006 * np.sin(4 * np.pi * phase + 0.5)
        droll = 0.012 * 2 * np.pi * rate * np.cos(2 * np.pi * phase)
        dpitch = 0.006 * 4 * np.pi * rate * np.cos(4 * np.pi * phase + 0.5)
        yaw, dyaw = sc.yaw(t)
        speed = sc.speed(t)
        # The noise-free ground forces: what accelerates the body.
        total = np.stack([c["fx"].sum(axis=1), c["fy"].sum(axis=1), c["fz"].sum(axis=1)], axis=-1)
        f_h = total / robot.mass_kg
        f_h[:, 0] += sc.stride_m * sc.gait.rate_dot(t)
        f_h[:, 1] += speed * dyaw
        cp, sp = np.cos(pitch), np.sin(pitch)
        cr, sr = np.cos(roll), np.sin(roll)
        gx = cp * f_h[:, 0] - sp * f_h[:, 2]
        gy = f_h[:, 1]
        gz = sp * f_h[:, 0] + cp * f_h[:, 2]
        imu_accel = np.stack([gx, cr * gy + sr * gz, -sr * gy + cr * gz], axis=-1)
        imu_gyro = np.stack(
            [
                droll - dyaw * sp,
                dpitch * cr + dyaw * sr * cp,
                -dpitch * sr + dyaw * cr * cp,
            ],
            axis=-1,
        )
        attitude = (roll, pitch, yaw)
        if self.noise:
            shake = (np.where(stance, c["roughness"], 0.0) ** 2).sum(axis=1) ** 0.5
            imu_accel += self.gauss(1.0, (n, 3)) * (0.1 * shake)[:, None]
            imu_accel += self.gauss(SIGMA["imu_accel"], (n, 3))
            imu_gyro += self.gauss(SIGMA["imu_gyro"], (n, 3)) + sc.gyro_bias * self.noise
            attitude = (
                roll + self.gauss(SIGMA["orientation"], (n,)),
                pitch + self.gauss(SIGMA["orientation"], (n,)),
                yaw + self.gauss(2.5 * SIGMA["orientation"], (n,)),
            )
        return Signals(
            t=t,
            stance=stance,
            body_patch=sc.layout.patch_at(sc.stride_m * phase),
            stance_patch=c["patch"].astype(np.int64),
            leg_accel=leg_accel,
            force=force,
            torque=torque,
            taxel_normal=taxel_normal,
            taxel_shear=taxel_shear,
            joint_position=joints["position"]
            + self.gauss(SIGMA["joint_position"], joints["position"].shape),
            joint_velocity=joints["velocity"]
            + self.gauss(SIGMA["joint_velocity"], joints["velocity"].shape),
            joint_effort=joints["effort"]
            + self.gauss(SIGMA["joint_effort"], joints["effort"].shape),
            joint_current=joints["current"]
            + self.gauss(SIGMA["joint_current"], joints["current"].shape),
            imu_accel=imu_accel,
            imu_gyro=imu_gyro,
            imu_orientation=quaternion(*attitude),
            roll=roll,
            pitch=pitch,
            yaw=yaw,
            yaw_rate=dyaw,
            speed=speed,
            heave=-c["sink"].mean(axis=1),
        )

    def contact(self, t: Array, dt: float) -> dict[str, Array]:
        """Foot forces and the contact state at times t, per leg: arrays (samples, legs)."""
        sc, robot = self.sc, self.sc.robot
        ph = sc.gait.legs(robot, t)
        legs = np.arange(len(robot.legs))[None, :]
        cycle = np.clip(ph.cycle, 0, sc.cycles - 1)
        patch = sc.stance_patch[legs, cycle]
        layout = sc.layout
        k = layout.column(patch, "stiffness")
        damp = layout.column(patch, "damping")
        mu = layout.column(patch, "friction")
        soft = layout.column(patch, "softness")
        stance = ph.stance
        s = ph.since
        dur = ph.stance_s
        p = ph.stance_progress

        # Normal load: immediate share by the stiffness ratio, the rest settling as c/k.
        a = k / (k + robot.leg_stiffness)
        settle = a + (1 - a) * (1 - np.exp(-s / (damp / k)))
        unload = np.sin(np.pi / 2 * np.clip((dur - s) / np.minimum(UNLOAD_S, 0.15 * dur), 0, 1))
        hump = 1 + 0.08 * np.cos(2 * np.pi * p)
        share = np.where(stance, settle * unload * hump * sc.load_scale[legs, cycle], 0.0)
        weight = robot.mass_kg * GRAVITY
        fq = weight * share / np.maximum(share.sum(axis=1, keepdims=True), 1.0)

        # Impact: impulse m_leg * v0 over sqrt(m_leg / k), averaged over each sample period.
        v0 = sc.touchdown_speed[legs, cycle]
        m = robot.leg_mass_kg
        t_imp = np.sqrt(m / k)
        delivered = np.where(
            stance, _smooth_g(s / t_imp) - _smooth_g(np.maximum(s - dt, 0.0) / t_imp), 0.0
        )
        impact_accel = v0 * delivered / dt
        omega = np.minimum(np.sqrt(k / m), 2 * np.pi * 0.4 * sc.rate_hz)
        zeta = np.clip(damp / (2 * np.sqrt(k * m)), 0.05, 0.95)
        ring = np.where(
            stance,
            0.02
            * v0
            * omega
            * np.exp(-zeta * omega * s)
            * np.sin(omega * np.sqrt(1 - zeta**2) * s),
            0.0,
        )
        fz = fq + m * impact_accel

        # Tangential: brake then push, inside the friction cone (slip beyond it).
        side = np.array([leg.side for leg in robot.legs])[None, :]
        dx = -0.08 * fq * np.cos(np.pi * p)
        dy = -side * 0.04 * fq
        demand = np.hypot(dx, dy)
        limit = mu * fq
        slip = stance & (demand > limit)
        scale = np.where(slip, 0.85 * limit / np.maximum(demand, 1e-12), 1.0)
        fx, fy = dx * scale, dy * scale
        if self.noise:
            chatter = self.gauss(1.0, fx.shape) * np.where(slip, 0.1 * limit, 0.0)
            fx = fx + chatter
        r = robot.pad_radius_m
        return {
            "stance": stance.astype(np.float64),
            "patch": patch.astype(np.float64),
            "softness": soft,
            "roughness": layout.column(patch, "roughness"),
            "fx": fx,
            "fy": fy,
            "fz": fz,
            "fq": fq,
            "slip": slip.astype(np.float64),
            "cop_x": np.where(stance, 0.6 * (2 * p - 1) * r * (1 - 0.5 * soft), 0.0),
            "cop_y": np.where(stance, -side * 0.15 * r, 0.0),
            "impact_accel": impact_accel,
            "ring": ring,
            "sink": fq / k,
            "swing_w": ph.swing_progress,
            "swing_s": ph.swing_s,
            "stance_p": p,
        }

    def joints(self, t: Array, c: dict[str, Array]) -> dict[str, Array]:
        """Joint angles, their backward-difference rates, torques and currents."""
        sc, robot = self.sc, self.sc.robot
        rate = sc.rate_hz
        stance = c["stance"] > 0
        p, w = c["stance_p"], c["swing_w"]
        sweep = np.arctan(sc.stride_m * sc.gait.duty / 2 / robot.reach_m)
        coxa = np.where(stance, sweep * (1 - 2 * p), -sweep * np.cos(np.pi * w))
        femur = 0.3 + np.where(stance, 0.0, FEMUR_LIFT * np.sin(np.pi * w))
        femur = femur - c["sink"] / robot.reach_m
        tibia = -1.2 + np.where(stance, 0.0, KNEE_FLEX * np.sin(np.pi * w))
        tibia = tibia - 0.5 * c["sink"] / robot.tibia_m
        angles = np.stack([coxa, femur, tibia], axis=-1)  # (samples, legs, 3)
        velocity = np.diff(angles, axis=0, prepend=angles[:1]) * rate
        accel = np.diff(velocity, axis=0, prepend=velocity[:1]) * rate
        inertia = 0.5 * robot.leg_mass_kg * robot.reach_m**2
        leg_weight = robot.leg_mass_kg * GRAVITY * 0.5 * robot.reach_m
        effort = np.stack(
            [
                -0.9 * robot.reach_m * c["fx"] + 0.01 * c["fy"],
                robot.reach_m * c["fz"] + leg_weight * np.cos(femur),
                -0.3 * robot.tibia_m * c["fz"] + 0.8 * robot.tibia_m * c["fx"],
            ],
            axis=-1,
        )
        effort = effort + inertia * accel + 0.01 * velocity
        current = effort / TORQUE_CONSTANT + 0.06 * np.tanh(velocity / 0.2)
        keep = slice(2, None)
        joints = len(robot.joints)
        if joints != 3:
            raise ValueError(f"robot {robot.kind}: the joint model has 3 joints per leg")
        return {
            name: value[keep].reshape(len(t) - 2, -1)
            for name, value in (
                ("position", angles),
                ("velocity", velocity),
                ("effort", effort),
                ("current", current),
            )
        }


class PathIntegrator:
    """Integrates speed and heading into east/north metres, chunk after chunk."""

    def __init__(self, rate_hz: float) -> None:
        self.dt = 1.0 / rate_hz
        self.east = 0.0
        self.north = 0.0
        self.last: tuple[float, float] | None = None  # east and north speed of the last sample

    def advance(self, speed: Array, heading: Array) -> tuple[Array, Array]:
        ve, vn = speed * np.cos(heading), speed * np.sin(heading)
        if self.last is None:
            prev_e, prev_n = np.r_[ve[0], ve[:-1]], np.r_[vn[0], vn[:-1]]
        else:
            prev_e, prev_n = np.r_[self.last[0], ve[:-1]], np.r_[self.last[1], vn[:-1]]
        steps_e = (ve + prev_e) * (self.dt / 2)
        steps_n = (vn + prev_n) * (self.dt / 2)
        if self.last is None:
            steps_e[0] = steps_n[0] = 0.0
        east = self.east + np.cumsum(steps_e)
        north = self.north + np.cumsum(steps_n)
        self.east, self.north = float(east[-1]), float(north[-1])
        self.last = (float(ve[-1]), float(vn[-1]))
        return east, north
