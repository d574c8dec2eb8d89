"""Names of every MJCF element the rest of the project looks up. Ids are always resolved by name."""

from __future__ import annotations

LEGS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
LEG_SIGNS: dict[str, tuple[float, float]] = {"FL": (1, 1), "FR": (1, -1), "RL": (-1, 1), "RR": (-1, -1)}

# Actuated joints per leg, in actuator order (robot/observation.py uses the same order).
MOTOR_JOINTS: tuple[str, ...] = ("hip_abduction", "hip_pitch", "knee_motor")
# Passive hinges of the two closed chains.
PASSIVE_JOINTS: tuple[str, ...] = ("knee", "ankle", "parallel_bar", "knee_rod")
LEG_BODIES: tuple[str, ...] = ("hip", "thigh", "shank", "foot", "parallel_bar", "knee_crank", "knee_rod")

TORSO = "torso"
TORSO_GEOM = "torso_box"
PAYLOAD = "payload"
IMU_SITE = "imu"
FLOOR = "floor"
HOME_KEY = "home"
SENSOR_QUAT = "imu_quat"
SENSOR_GYRO = "imu_gyro"
SENSOR_ACC = "imu_acc"
SENSOR_VEL = "torso_velocity"


def body(leg: str, part: str) -> str:
    return f"{leg}_{part}"


def joint(leg: str, name: str) -> str:
    return f"{leg}_{name}"


def actuator(leg: str, name: str) -> str:
    return f"{leg}_{name}"


def foot_site(leg: str) -> str:
    return f"{leg}_foot"


def hip_geom(leg: str) -> str:
    return f"{leg}_hip_motors"


def foot_geom(leg: str) -> str:
    return f"{leg}_foot_contact"


def spring_tendon(leg: str) -> str:
    return f"{leg}_knee_spring"


def equality(leg: str, loop: str) -> str:
    """loop: 'pantograph' (bar to heel) or 'knee_drive' (rod to shank lever)."""
    return f"{leg}_{loop}"


def actuator_names() -> list[str]:
    return [actuator(leg, j) for leg in LEGS for j in MOTOR_JOINTS]
