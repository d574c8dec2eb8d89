"""The design bank: N designs from the box, each with its own MJX model fields.

Every env carries its own design and draws a new one at every reset (the thesis fixes one set D′
for the whole run; brax draws domain randomisation once per run). A design's model fields include
constants MuJoCo derives on the host (`mj_setConst`: invweight0, subtree masses, ...), which cannot
be recomputed inside a jitted reset. So the bank precomputes them for many designs — each with its
own torso mass/inertia/CoM randomisation (Tab. V), which changes those constants too — and a reset
draws a row. With the default 16384 rows and 150M steps (~150k episodes) each row is met ~10 times.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from codesign.env.config import EnvConfig
from geometry.design import BOX_HIGH, BOX_LOW, Design, snap_wheel_diameter
from mjcf_builder.fields import design_fields
from mjcf_builder.params import TorsoRandomisation, model_params


@dataclasses.dataclass(frozen=True)
class DesignBank:
    """Host arrays, one row per bank entry."""

    designs: np.ndarray  # (B, 5)
    fields: dict[str, np.ndarray]  # MjModel field -> (B, ...)
    home_qpos: np.ndarray  # (B, nq)
    standing: np.ndarray  # (B, 12) standing motor targets
    height: np.ndarray  # (B,) torso height standing

    @property
    def size(self) -> int:
        return len(self.designs)


def sample_designs(n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform in the box, ø snapped onto {0} ∪ [5, 50] (see Design.from_box)."""
    d = rng.uniform(BOX_LOW, BOX_HIGH, size=(n, 5))
    d[:, 3] = snap_wheel_diameter(d[:, 3])
    return d


def torso_randomisation(n: int, config: EnvConfig, rng: np.random.Generator) -> TorsoRandomisation | None:
    if not config.domain_randomisation:
        return None
    com = np.zeros((n, 3))
    com[:, 0] = rng.uniform(*config.torso_com_offset_x, size=n)
    return TorsoRandomisation(rng.uniform(*config.torso_mass_scale, size=n),
                              rng.uniform(*config.torso_inertia_scale, size=n), com)


def build_bank(config: EnvConfig, *, seed: int = 0, designs: np.ndarray | None = None,
               randomise_torso: bool | None = None) -> DesignBank:
    """A bank of `config.design_bank_size` random designs, or exactly `designs` (evaluation)."""
    rng = np.random.default_rng(seed)
    if designs is None and config.fixed_design:
        d = np.tile(np.asarray(config.fixed_design, dtype=np.float64), (config.design_bank_size, 1))
    elif designs is None:
        d = sample_designs(config.design_bank_size, rng)
    else:
        d = np.array([x.as_vector() if isinstance(x, Design) else x for x in designs], dtype=np.float64)
    use_dr = config.domain_randomisation if randomise_torso is None else randomise_torso
    torso = torso_randomisation(len(d), dataclasses.replace(config, domain_randomisation=use_dr), rng)
    fields, _ = design_fields(d, payload_kg=config.payload_kg, torso=torso)
    params = model_params(d, payload_kg=config.payload_kg, torso=torso)
    return DesignBank(d, fields, fields["key_qpos"][:, 0].copy(), params.standing_motor, params.home_height)
