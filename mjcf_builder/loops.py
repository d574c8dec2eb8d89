"""How far the closed kinematic loops are open: the distance between the two anchors of every
`connect` equality, for C MuJoCo's MjData and for batched MJX data alike.

A connect constraint ties a point fixed in body 1 (`eq_data[e, 0:3]`) to a point fixed in body 2
(`eq_data[e, 3:6]`); MuJoCo enforces it softly, so the residual is the physics' own measure of how
well the four-bar and knee-rod loops hold. MuJoCo reports constraint violations only as solver
residuals (`efc_pos`), which MJX and MJWarp lay out differently, so this measures them from body
poses, which every backend has.
"""

from __future__ import annotations

import mujoco
import numpy as np


def connect_ids(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(equality ids, body-1 ids, body-2 ids) of the model's connect equalities."""
    eqs = np.flatnonzero(np.asarray(m.eq_type) == mujoco.mjtEq.mjEQ_CONNECT)
    return eqs, np.asarray(m.eq_obj1id)[eqs], np.asarray(m.eq_obj2id)[eqs]


def connect_gaps(xp, ids: tuple[np.ndarray, np.ndarray, np.ndarray], eq_data, xpos, xmat):
    """Anchor distance (m) of each connect equality, shape (n_connect,).

    `xp` is numpy or jax.numpy; `ids` from `connect_ids`; `eq_data` (neq, 11) of this model or
    design, `xpos` (nbody, 3) and `xmat` (nbody, 9) or (nbody, 3, 3) of one state.
    """
    eqs, b1, b2 = ids
    rot = xp.reshape(xmat, (-1, 3, 3))
    data = eq_data[eqs]
    p1 = xpos[b1] + xp.einsum("nij,nj->ni", rot[b1], data[:, 0:3])
    p2 = xpos[b2] + xp.einsum("nij,nj->ni", rot[b2], data[:, 3:6])
    return xp.linalg.norm(p1 - p2, axis=-1)


def loop_gaps(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """The connect gaps (m) of a C MuJoCo model and state."""
    return connect_gaps(np, connect_ids(m), m.eq_data, d.xpos, d.xmat)
