"""What standing costs each design in the model (docs/model.md, "The cost of transport against the
hardware", cause 1): both leg motors sit at the hip, so the hip-pitch and knee motors hold equal and
opposite static torques, and the knee spring (on flexion θ1 − θ2) relieves both at once."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from geometry import Design  # noqa: E402
from mjcf_builder.standing import settled_torques  # noqa: E402
from robot.energy import PowerModel  # noqa: E402


def _settled_torques(name: str) -> np.ndarray:
    return settled_torques(Design.named(name) if "," not in name else Design.parse(name))


def test_hip_and_knee_hold_equal_and_opposite_static_torques_and_the_spring_relieves_both():
    pm = PowerModel()
    loss = {}
    for name in ("d1n", "d2n", "1,1,1,50,10"):
        f = _settled_torques(name)
        hip, knee = f[:, 1].mean(), f[:, 2].mean()
        assert hip == pytest.approx(-knee, rel=0.1, abs=0.05), name  # the parallel drive: one lever, both signs
        loss[name] = float(((f / pm.torque_constant) ** 2).sum() * pm.resistance_ohm)
        if name == "d1n":
            assert 1.4 < knee < 2.1  # the gravity load of a 6.5 kg robot on four legs
        if name == "d2n":
            assert abs(knee) < 0.6  # its 1.40 N·m spring nearly cancels the 1.7 N·m load
        if name == "1,1,1,50,10":
            assert knee < -3.0  # the box's stiffest spring over-compensates at the stand
    assert loss["d2n"] < 0.2 * loss["d1n"]  # ~1.6 W vs ~15 W of winding loss standing
    assert loss["1,1,1,50,10"] > 3 * loss["d1n"]
