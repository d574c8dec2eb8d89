"""`design_fields(designs)`: batched MjModel fields for N designs, ready to vmap over an mjx.Model.

Row i of every returned field, put into the nominal model, gives the model `build(designs[i])`
compiles: `tests/mjcf_builder/test_fields.py` compares them field by field. Explicit fields come from
`mjcf_builder.params.model_params` (the same function `build` uses); the derived constants that MuJoCo
computes from positions and masses at qpos0 are recomputed per design with MuJoCo's own
`mj_setConst`, so nothing is re-implemented and nothing drifts.

Designs of a space whose parameters drive robot-spec numbers beyond λ1, λ2, λ3, ø, o (the second
space's hip spacing and foot radius) are batched through a batch spec holding those numbers per design
(`geometry.spec.batched_spec`, PER_DESIGN_FIELDS): `model_params` then gives each row what the design's
own spec gives `build`. A space driving any other spec number is refused (`unbatched`).

Fields that differ between compiled designs but are *not* returned, and why:
- `bvh_aabb`: bounding volumes of the compiler's mid-phase; MJX does not read them, and with
  feet-only contacts against a plane C MuJoCo does not use them either.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from geometry.design import CORE_TARGETS, THESIS, Design
from geometry.errors import DesignError
from geometry.space import DesignSpace, load_space
from geometry.spec import PER_DESIGN_FIELDS, batched_spec
from mjcf_builder import names
from mjcf_builder.build import compile_model
from mjcf_builder.params import ModelParams, TorsoRandomisation, check_payload, model_params

# Set from model_params.
EXPLICIT_FIELDS = (
    "body_pos", "body_quat", "body_mass", "body_ipos", "body_iquat", "body_inertia", "geom_pos", "geom_size",
    "geom_rbound", "geom_aabb", "site_pos", "eq_data", "tendon_stiffness", "tendon_lengthspring",
    "qpos0", "qpos_spring", "key_qpos", "key_ctrl",
)
# Recomputed by mj_setConst from the explicit ones.
DERIVED_FIELDS = (
    "body_subtreemass", "body_invweight0", "dof_invweight0", "dof_M0", "dof_length", "tendon_length0",
    "tendon_invweight0", "actuator_acc0", "actuator_length0", "cam_pos0", "cam_poscom0", "cam_mat0",
    "light_pos0", "light_poscom0", "light_dir0",
)
# Read by the simulation step; the rest (keyframes, camera and light constants) serve viewers and resets.
SIMULATION_FIELDS = tuple(f for f in EXPLICIT_FIELDS + DERIVED_FIELDS
                          if not f.startswith(("key_", "cam_", "light_")))


# The training env's contacts: feet only (docs/model.md, "Contacts": what it costs and why).
TRAINING_CONTACTS = "feet"


@functools.lru_cache(maxsize=4)
def nominal_model(payload_kg: float = 0.0) -> mujoco.MjModel:
    """The compiled nominal (d1n) model on its floor, with the training contacts; every batch is
    expressed against it."""
    return compile_model(Design.named("d1n"), payload_kg=payload_kg, contacts=TRAINING_CONTACTS)


def explicit_fields(m: mujoco.MjModel, p: ModelParams) -> dict[str, np.ndarray]:
    """The explicit fields for every design of the params, as (N, ...) arrays over the model's."""
    n = p.n
    out = {f: np.repeat(getattr(m, f)[None], n, axis=0) for f in EXPLICIT_FIELDS}
    body = lambda name: m.body(name).id  # noqa: E731
    for name, inertial in p.inertial.items():
        b = body(name)
        out["body_mass"][:, b] = inertial.mass
        out["body_ipos"][:, b] = inertial.ipos
        out["body_iquat"][:, b] = inertial.iquat
        out["body_inertia"][:, b] = inertial.inertia
    for name, pos in p.body_pos.items():
        out["body_pos"][:, body(name)] = pos
    out["body_pos"][:, body(names.TORSO)] = np.stack([np.zeros(n), np.zeros(n), p.home_height], axis=1)
    for name, pos in p.geom_pos.items():
        out["geom_pos"][:, m.geom(name).id] = pos
    for name, size in p.geom_size.items():
        g = m.geom(name).id
        radius, half = size[:, 0], size[:, 1]
        out["geom_size"][:, g] = size
        out["geom_rbound"][:, g] = half + radius  # capsule along z
        out["geom_aabb"][:, g] = np.stack([np.zeros(n)] * 3 + [radius, radius, half + radius], axis=1)
    for name, radius in p.sphere_size.items():  # the feet's contact spheres
        g = m.geom(name).id
        out["geom_size"][:, g, 0] = radius
        out["geom_rbound"][:, g] = radius
        out["geom_aabb"][:, g] = np.stack([np.zeros(n)] * 3 + [radius] * 3, axis=1)
    for name, pos in p.site_pos.items():
        out["site_pos"][:, m.site(name).id] = pos
    for name, (a1, a2) in p.connect.items():
        e = m.equality(name).id
        out["eq_data"][:, e, 0:3], out["eq_data"][:, e, 3:6] = a1, a2
    for name, (k, length) in p.spring.items():
        t = m.tendon(name).id
        out["tendon_stiffness"][:, t] = k
        out["tendon_lengthspring"][:, t] = length
    z = m.jnt_qposadr[m.joint("root").id] + 2
    out["qpos0"][:, z] = out["qpos_spring"][:, z] = out["key_qpos"][:, 0, z] = p.home_height
    for name, q in p.body_quat.items():
        out["body_quat"][:, body(name)] = q
    for name, value in p.home_joint.items():
        adr = m.jnt_qposadr[m.joint(name).id]
        out["key_qpos"][:, 0, adr] = out["qpos0"][:, adr] = value
    out["key_ctrl"][:, 0] = p.home_ctrl
    return out


def unbatched(space: DesignSpace) -> list[str]:
    """One line per parameter of `space` that drives a robot-spec number the batched fields cannot hold
    per design (empty: every design of the space batches). A number outside PER_DESIGN_FIELDS, or a
    driven part's dimension outside the driven mass table's range, cannot."""
    from geometry.mass_table import DRIVEN_PARTS, driven_table
    from geometry.spec import spec_fields

    out = []
    driven = {path: kind for kind, path in DRIVEN_PARTS.items()}
    for p in space.parameters:
        for d in p.drives:
            if d.target in CORE_TARGETS:
                continue
            if d.target not in PER_DESIGN_FIELDS:
                out.append(f"design space {space.name} ({space.file}): parameter {p.name} drives spec field "
                           f"{d.target}, which the batched model fields cannot vary per design (they vary "
                           f"λ1, λ2, λ3, ø, o and {', '.join(PER_DESIGN_FIELDS)})")
            elif d.target in driven:
                k = spec_fields()[d.target] if d.kind == "scale" else 1.0
                lo, hi = p.low * k, p.high * k
                t_lo, t_hi = driven_table().domains[driven[d.target]]
                if lo < t_lo or hi > t_hi:
                    out.append(f"design space {space.name} ({space.file}): parameter {p.name} drives spec field "
                               f"{d.target} over {lo:g} to {hi:g}; the driven mass table holds the "
                               f"{driven[d.target]} over {t_lo:g} to {t_hi:g} only (geometry.mass_table.DRIVEN_PARTS)")
    return out


def batch_of(designs, space: DesignSpace | str | None, *, validate: bool = True):
    """(N, 5) thesis quantities and the spec to build them on (None: the packaged spec) of `designs`:
    (N, 5) thesis vectors, `Design`s of one space, or (N, dimension) vectors of `space`; `validate`
    checks every row as a `Design` of its space would be."""
    if space is None and len(designs) and all(isinstance(d, Design) for d in designs):
        spaces = {d.space for d in designs}
        if len(spaces) > 1:
            raise DesignError(f"designs of {len(spaces)} design spaces in one batch: "
                              f"{', '.join(sorted(x.name for x in spaces))}")
        space = spaces.pop()
        rows = [d.space_vector() for d in designs]
    else:
        rows = designs
    space = THESIS if space is None else load_space(space)
    if any(isinstance(d, Design) for d in rows):
        raise DesignError("give Designs alone, or vectors with their space")
    arr = np.array(rows, dtype=np.float64)
    if space == THESIS:
        if arr.ndim != 2 or arr.shape[1] != 5:
            raise ValueError(f"designs must have shape (N, 5), got {arr.shape}")
        for row in arr if validate else ():  # the same refusals as Design (ranges, NaN)
            Design.from_vector(row.tolist())
        return arr, None
    if arr.ndim != 2 or arr.shape[1] != space.dimension:
        raise ValueError(f"designs of design space {space.name} must have shape (N, {space.dimension}), "
                         f"got {arr.shape}")
    refused = unbatched(space)
    if refused:
        raise DesignError(refused[0])
    for row in arr if validate else ():  # ranges, NaN, constraints
        Design.from_vector(row.tolist(), space)
    values = space.spec_values(arr)
    return space.quantities(arr), (batched_spec(values) if values else None)


def design_fields(designs, *, payload_kg: float = 0.0, torso: "TorsoRandomisation | None" = None,
                  space: DesignSpace | str | None = None) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Batched model fields for designs (N, 5), a list of `Design` (of one space), or (N, dimension)
    vectors of `space`.

    Returns (fields, in_axes): fields maps MjModel field names to arrays with a leading axis of N;
    in_axes maps the same names to 0. With an mjx.Model `mx`:
    `batched = mx.tree_replace({k: jnp.asarray(v) for k, v in fields.items()})` and
    `jax.vmap(step, in_axes=(mx.tree_replace(dict.fromkeys(fields, 0)) with None elsewhere, ...))`;
    `mjx_batched` does exactly that. `torso` randomises the torso's mass, inertia and CoM per row
    (domain randomisation that changes the derived constants, so it belongs here).
    """
    payload_kg = check_payload(payload_kg)
    arr, spec = batch_of(designs, space)
    p = model_params(arr, spec, payload_kg=payload_kg, torso=torso)
    m = _copy(nominal_model(payload_kg))
    data = mujoco.MjData(m)
    out = explicit_fields(m, p)
    out |= {f: np.empty((len(arr),) + getattr(m, f).shape) for f in DERIVED_FIELDS}
    targets = {f: getattr(m, f) for f in EXPLICIT_FIELDS + DERIVED_FIELDS}  # views into the model
    for i in range(len(arr)):
        for f in EXPLICIT_FIELDS:
            targets[f][...] = out[f][i]
        mujoco.mj_setConst(m, data)
        for f in DERIVED_FIELDS:
            out[f][i] = targets[f]
    fields = EXPLICIT_FIELDS + DERIVED_FIELDS
    return out, dict.fromkeys(fields, 0)


def _copy(m: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.deepcopy(m)


def mjx_batched(mx, fields: dict[str, np.ndarray]):
    """An mjx.Model whose design fields carry a leading batch axis, and its vmap in_axes.

    Fields the MJX model does not have, or holds as static numpy metadata (keyframes, qpos0), are
    skipped: the simulation step does not read them, and the trainer builds its initial states itself.
    """
    import jax
    import jax.numpy as jnp

    present = {k: v for k, v in fields.items() if isinstance(getattr(mx, k, None), jax.Array)}
    batched = mx.tree_replace({k: jnp.asarray(v, dtype=getattr(mx, k).dtype) for k, v in present.items()})
    in_axes = jax.tree_util.tree_map(lambda _: None, mx).tree_replace(dict.fromkeys(present, 0))
    return batched, in_axes
