"""Robots and gaits of the synthetic logs.

A gait is one phase clock shared by all legs: leg i is at cycle phase `phase(t) + offset_i`
(mod 1) and stands on the ground while that phase is below the duty factor. The clock's
frequency wanders by a few per cent (three slow sinusoids drawn from the seed), and its
phase is the exact integral of that frequency, so any sample can be computed on its own:
long logs are generated in chunks without carrying state. The body moves one stride per
cycle, so the distance walked is `stride_m * phase(t)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["ROBOTS", "Gait", "Leg", "LegPhases", "Robot"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Leg:
    name: str
    hip_x: float  # m, forward of the body centre
    hip_y: float  # m, left of the body centre (negative: right legs)
    offset: float  # gait phase offset in [0, 1)

    @property
    def side(self) -> float:
        """+1 for a left leg, -1 for a right leg."""
        return 1.0 if self.hip_y > 0 else -1.0


@dataclass(frozen=True)
class Robot:
    """A synthetic legged robot: geometry, masses and its default gait."""

    kind: str  # hexapod | quadruped
    name: str  # robot name of the profile, says synthetic
    profile: str  # builtin profile that ingests its logs
    gait: str  # tripod | trot
    legs: tuple[Leg, ...]
    joints: tuple[str, ...]  # joint names per leg, proximal to distal: <leg>_<joint>
    mass_kg: float
    gait_hz: float  # default gait frequency
    duty: float  # default duty factor
    speed_mps: float  # default walking speed
    leg_mass_kg: float  # effective mass of the lower leg stopped at touchdown
    leg_stiffness: float  # N/m, compliance of the leg in series with the ground
    touchdown_speed: float  # m/s, downward foot speed at touchdown
    reach_m: float  # horizontal hip-to-foot distance
    femur_m: float
    tibia_m: float
    pad_radius_m: float  # taxel ring radius on the foot pad
    sensor_height_m: float  # force-torque sensor above the sole

    @property
    def leg_names(self) -> list[str]:
        return [leg.name for leg in self.legs]

    @property
    def joint_names(self) -> list[str]:
        return [f"{leg.name}_{joint}" for leg in self.legs for joint in self.joints]

    def groups(self) -> list[list[str]]:
        """Legs that move together (same phase offset), in order of offset."""
        offsets = sorted({leg.offset for leg in self.legs})
        return [[leg.name for leg in self.legs if leg.offset == o] for o in offsets]


def _hexapod() -> Robot:
    # Tripod gait: lf, rm, lr touch down together, half a cycle before rf, lm, rr.
    legs = (
        Leg("lf", 0.20, 0.12, 0.0),
        Leg("lm", 0.00, 0.15, 0.5),
        Leg("lr", -0.20, 0.12, 0.0),
        Leg("rf", 0.20, -0.12, 0.5),
        Leg("rm", 0.00, -0.15, 0.0),
        Leg("rr", -0.20, -0.12, 0.5),
    )
    return Robot(
        kind="hexapod",
        name="synthetic-hexapod",
        profile="sim-hexapod",
        gait="tripod",
        legs=legs,
        joints=("coxa", "femur", "tibia"),
        mass_kg=6.0,
        gait_hz=1.0,
        duty=0.6,
        speed_mps=0.25,
        leg_mass_kg=0.15,
        leg_stiffness=4.0e3,
        touchdown_speed=0.25,
        reach_m=0.18,
        femur_m=0.10,
        tibia_m=0.14,
        pad_radius_m=0.012,
        sensor_height_m=0.02,
    )


def _quadruped() -> Robot:
    # Trot: the diagonal pairs lf+rh and rf+lh alternate.
    legs = (
        Leg("lf", 0.25, 0.10, 0.0),
        Leg("rf", 0.25, -0.10, 0.5),
        Leg("lh", -0.25, 0.10, 0.5),
        Leg("rh", -0.25, -0.10, 0.0),
    )
    return Robot(
        kind="quadruped",
        name="synthetic-quadruped",
        profile="sim-quadruped",
        gait="trot",
        legs=legs,
        joints=("hip", "thigh", "calf"),
        mass_kg=12.0,
        gait_hz=1.6,
        duty=0.6,
        speed_mps=0.5,
        leg_mass_kg=0.3,
        leg_stiffness=8.0e3,
        touchdown_speed=0.3,
        reach_m=0.10,
        femur_m=0.21,
        tibia_m=0.21,
        pad_radius_m=0.015,
        sensor_height_m=0.025,
    )


ROBOTS: dict[str, Robot] = {"hexapod": _hexapod(), "quadruped": _quadruped()}


@dataclass(frozen=True)
class Gait:
    """The phase clock: frequency f(t) = gait_hz * (1 + sum_j a_j sin(2 pi nu_j t + theta_j))."""

    gait_hz: float
    duty: float
    amplitude: tuple[float, ...] = ()
    frequency: tuple[float, ...] = ()
    phase0: tuple[float, ...] = ()

    @classmethod
    def drawn(cls, gait_hz: float, duty: float, rng: np.random.Generator) -> Gait:
        """A gait whose frequency wanders by about 3 % over tens of seconds."""
        return cls(
            gait_hz,
            duty,
            tuple(float(a) for a in rng.uniform(0.005, 0.012, 3)),
            tuple(float(f) for f in rng.uniform(0.01, 0.15, 3)),
            tuple(float(p) for p in rng.uniform(0.0, 2 * np.pi, 3)),
        )

    def _parts(self) -> tuple[Array, Array, Array]:
        return (
            np.asarray(self.amplitude, dtype=np.float64),
            2 * np.pi * np.asarray(self.frequency, dtype=np.float64),
            np.asarray(self.phase0, dtype=np.float64),
        )

    def phase(self, t: Array) -> Array:
        """Cycles elapsed at times t (s): the integral of the frequency from 0."""
        a, w, p = self._parts()
        t = np.asarray(t, dtype=np.float64)
        if not a.size:
            return self.gait_hz * t
        wander = ((np.cos(p) - np.cos(np.multiply.outer(t, w) + p)) / w) @ a
        return np.asarray(self.gait_hz * (t + wander), dtype=np.float64)

    def rate(self, t: Array) -> Array:
        """The gait frequency (Hz) at times t."""
        a, w, p = self._parts()
        t = np.asarray(t, dtype=np.float64)
        if not a.size:
            return np.full_like(t, self.gait_hz)
        wander = np.sin(np.multiply.outer(t, w) + p) @ a
        return np.asarray(self.gait_hz * (1.0 + wander), dtype=np.float64)

    def rate_dot(self, t: Array) -> Array:
        """d/dt of the gait frequency (Hz/s)."""
        a, w, p = self._parts()
        t = np.asarray(t, dtype=np.float64)
        if not a.size:
            return np.zeros_like(t)
        slope = np.cos(np.multiply.outer(t, w) + p) @ (a * w)
        return np.asarray(self.gait_hz * slope, dtype=np.float64)

    def legs(self, robot: Robot, t: Array) -> LegPhases:
        """Where every leg is in its cycle at times t: arrays (samples, legs)."""
        t = np.asarray(t, dtype=np.float64)
        offsets = np.array([leg.offset for leg in robot.legs])
        phi = self.phase(t)[:, None] + offsets[None, :]
        cycle = np.floor(phi)
        u = phi - cycle
        f = self.rate(t)[:, None]
        return LegPhases(
            cycle=cycle.astype(np.int64),
            u=u,
            stance=u < self.duty,
            since=np.where(u < self.duty, u, u - self.duty) / f,
            stance_s=np.broadcast_to(self.duty / f, u.shape),
            swing_s=np.broadcast_to((1.0 - self.duty) / f, u.shape),
            until=(1.0 - u) / f,
        )


@dataclass(frozen=True)
class LegPhases:
    """Per sample and leg: the cycle, its phase u in [0, 1), and times within the phase."""

    cycle: npt.NDArray[np.int64]  # cycle index; stance of cycle c starts at phase c - offset
    u: Array
    stance: npt.NDArray[np.bool_]
    since: Array  # s since touchdown (stance) or lift-off (swing)
    stance_s: Array  # stance duration (s)
    swing_s: Array  # swing duration (s)
    until: Array  # s until the next touchdown

    @property
    def stance_progress(self) -> Array:
        """0 at touchdown, 1 at lift-off; 0 during swing."""
        return np.where(self.stance, self.since / self.stance_s, 0.0)

    @property
    def swing_progress(self) -> Array:
        """0 at lift-off, 1 at touchdown; 0 during stance."""
        return np.where(self.stance, 0.0, self.since / self.swing_s)
