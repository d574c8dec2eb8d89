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
from geometry.design import BOX_HIGH, BOX_LOW, THESIS, Design, snap_wheel_diameter
from geometry.errors import DesignError, DesignSpaceError
from geometry.space import DesignSpace
from mjcf_builder.fields import batch_of, design_fields
from mjcf_builder.params import TorsoRandomisation, model_params


@dataclasses.dataclass(frozen=True)
class DesignBank:
    """Host arrays, one row per bank entry."""

    designs: np.ndarray  # (B, 5) the five thesis quantities [λ1, λ2, λ3, ø, o] (the spring's physics)
    fields: dict[str, np.ndarray]  # MjModel field -> (B, ...)
    home_qpos: np.ndarray  # (B, nq)
    standing: np.ndarray  # (B, 12) standing motor targets
    height: np.ndarray  # (B,) torso height standing
    # (B, dimension) the designs over the env's design space, its order and units (what the policy's
    # design observation is made of, `DesignSpace.observe`); None: `designs` (the thesis's space)
    values: np.ndarray | None = None

    @property
    def size(self) -> int:
        return len(self.designs)

    @property
    def space_values(self) -> np.ndarray:
        return self.designs if self.values is None else self.values


def sample_designs(n: int, rng: np.random.Generator, space: DesignSpace | None = None) -> np.ndarray:
    """Uniform in the space's sampling box, snapped onto its allowed set (thesis: ø onto {0} ∪ [5, 50],
    see Design.from_box); rows that break a constraint are drawn again. (n, dimension), space order."""
    if space is None or space == THESIS:  # the thesis's draws, as before design spaces existed
        d = rng.uniform(BOX_LOW, BOX_HIGH, size=(n, 5))
        d[:, 3] = snap_wheel_diameter(d[:, 3])
        return d
    d = space.snap(rng.uniform(space.box_low, space.box_high, size=(n, space.dimension)))
    for _ in range(1000):
        bad = ~space.feasible(d)
        if not bad.any():
            return d
        d[bad] = space.snap(rng.uniform(space.box_low, space.box_high, size=(int(bad.sum()), space.dimension)))
    raise DesignSpaceError(f"{space.file}: fewer than one in 1000 uniform draws of the box satisfy its "
                           "constraints; sample it another way or widen the constraints")


def core_vectors(designs: np.ndarray, space: DesignSpace) -> np.ndarray:
    """Space vectors (B, dimension) as the five thesis quantities (B, 5) (`DesignSpace.core_vectors`)."""
    return space.core_vectors(designs)


def torso_randomisation(n: int, config: EnvConfig, rng: np.random.Generator) -> TorsoRandomisation | None:
    if not config.domain_randomisation:
        return None
    com = np.zeros((n, 3))
    com[:, 0] = rng.uniform(*config.torso_com_offset_x, size=n)
    return TorsoRandomisation(rng.uniform(*config.torso_mass_scale, size=n),
                              rng.uniform(*config.torso_inertia_scale, size=n), com)


def _refuse_other_spaces(designs, space: DesignSpace) -> None:
    for x in designs:
        if isinstance(x, Design) and x.space != space:
            raise DesignSpaceError(
                f"design {x.label()} is of design space {x.space.name} ({x.space.file}), but this env draws "
                f"from design space {space.name} ({space.file})")


def space_rows(designs, space: DesignSpace) -> np.ndarray:
    """`designs` given to an env of `space` as (B, dimension) vectors of it: `Design`s of it, or arrays
    as the evaluators give them (`DesignSpace.evaluated_vectors`: the five thesis quantities (B, 5) of a
    space whose parameters drive only those, else the space's own vectors); not a mix of the two."""
    _refuse_other_spaces(designs, space)
    kinds = {isinstance(x, Design) for x in designs}
    if kinds == {True}:
        return np.array([x.space_vector() for x in designs], dtype=np.float64)
    if kinds == {True, False}:
        raise DesignError("give the env Designs or design vectors, not a mix of both")
    return space.from_evaluated(np.array(designs, dtype=np.float64))


def build_bank(config: EnvConfig, *, seed: int = 0, designs: np.ndarray | None = None,
               randomise_torso: bool | None = None) -> DesignBank:
    """A bank of `config.design_bank_size` random designs of `config.space`, or exactly `designs`
    (evaluation: `Design`s of that space, or its vectors as the evaluators take them)."""
    rng = np.random.default_rng(seed)
    space = config.space
    if space == THESIS:  # the thesis's rows, as before design spaces existed
        if designs is None and config.fixed_design:
            d = np.tile(np.asarray(config.fixed_design, dtype=np.float64), (config.design_bank_size, 1))
        elif designs is None:
            d = sample_designs(config.design_bank_size, rng, space)
        else:
            _refuse_other_spaces(designs, space)
            d = np.array([x.as_vector() if isinstance(x, Design) else x for x in designs], dtype=np.float64)
        values = None
        fields_of = d
    else:
        if designs is None and config.fixed_design:
            values = np.tile(np.asarray(config.fixed_design, dtype=np.float64), (config.design_bank_size, 1))
        elif designs is None:
            values = sample_designs(config.design_bank_size, rng, space)
        else:
            values = space_rows(designs, space)
        d = space.quantities(values)
        fields_of = values
    use_dr = config.domain_randomisation if randomise_torso is None else randomise_torso
    torso = torso_randomisation(len(d), dataclasses.replace(config, domain_randomisation=use_dr), rng)
    fields, _ = design_fields(fields_of, payload_kg=config.payload_kg, torso=torso,
                              space=None if values is None else space)
    standing, height = fields_standing(fields_of, config, torso, None if values is None else space)
    return DesignBank(d, fields, fields["key_qpos"][:, 0].copy(), standing, height, values)


def fields_standing(rows: np.ndarray, config: EnvConfig, torso, space: DesignSpace | None):
    """(standing motor targets (B, 12), standing torso height (B,)) of the rows, as their fields have them."""
    core, spec = batch_of(rows, space, validate=False)  # design_fields validated them
    params = model_params(core, spec, payload_kg=config.payload_kg, torso=torso)
    return params.standing_motor, params.home_height
