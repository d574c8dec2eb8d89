"""What standing costs a design: the motors' torques after it settles at its `home` keyframe.

The keyframe's controls hold the static load and the springs' feed-forward (`ModelParams.home_ctrl`);
C MuJoCo steps the model for `seconds` so that the loop and contact forces settle. Used by
bench/hardware_tables.py and tests/mjcf_builder/test_standing_torques.py (docs/model.md, "The cost
of transport against the hardware").
"""

from __future__ import annotations

import numpy as np

from geometry.design import Design


def settled_torques(design: Design, seconds: float = 2.0) -> np.ndarray:
    """Actuator forces (4 legs × [hip abduction, hip pitch, knee]) in N·m after `seconds` at `home`."""
    import mujoco

    from mjcf_builder.build import compile_model

    m = compile_model(design)
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home"))
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, data)
    return data.actuator_force.reshape(4, 3).copy()
