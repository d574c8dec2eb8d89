"""`dogger inertia-check`: each body's mass, CoM and inertia from every source we have, side by side.

Sources, all in the MJCF body frames (origin on the joint axis, x forward, z up in the straight-leg
pose), inertia about the CoM in body axes:

- CAD: the OCC solids of this design (`geometry.parts.leg_parts(with_solids=True)`), print-aware
  density ρ·(S − (1 − f)·C) from the solid S and its infill core C. The reference.
- mesh: the exported meshes. `printable.export.mesh_of` tessellates the solid and, the same way, its
  core; trimesh integrates both and the same construction ρ·(S_mesh − (1 − f)·C_mesh) gives the
  printed part (not a mass ratio: the core sits inside the walls, so a ratio would get the CoM and
  inertia of the infill wrong).
- MJCF: the compiled model (`compile_model`): body_mass, body_ipos, body_inertia rotated by
  body_iquat back to body axes. It is built from the polynomial mass table.
- CAD URDF (optional): a URDF exported from the user's own CAD (onshape-to-robot, SolidWorks
  exporter, ...), its links mapped onto our bodies by name.

CAD and mesh parts go through `mjcf_builder.params.body_moments`, the composition the model builder
uses (bought items, placements on the body, mirrored right legs), so only the part moments differ.

Tolerances (each source against the CAD reference): mass 1 % relative; inertia 2 % in its worst
direction: the largest |μ − 1| over the eigenvalues μ of I_CAD^(-1/2) · I · I_CAD^(-1/2), i.e. the largest
relative error of ωᵀIω over all rotation axes ω. It compares the principal moments (a 10 % error in the
smallest moment reads 10 %, where the Frobenius norm of the tensor, dominated by the largest moments,
read ~1 %) and the principal axes (a turn of the axes between two moments a ≠ b reads about
|a − b|/√(ab) times the angle), and ignores a turn between equal moments, which changes nothing. The
principal moments, the angle of the principal axes and the Frobenius norm are reported beside it.
CoM 2 mm, because an inertia about the CoM says nothing about where the CoM is. The robot's total mass
is checked at 1 % too. A CAD URDF whose mass or inertia is not physical (NaN, not positive, or
principal moments that break the triangle inequality) is refused as bad input.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import tomllib
from pathlib import Path

import numpy as np

from geometry.catalogue import CATALOGUE, parts_for
from geometry.design import Design
from geometry.kinematics import LegLengths, frame_points
from geometry.massprops import MassProps, Moments, mesh_moments, printed_moments
from geometry.spec import RobotSpec
from mjcf_builder import names

REFERENCE = "CAD"
SOURCES = ("CAD", "mesh", "MJCF", "CAD URDF")
TOTAL = "(robot total)"


class InputError(ValueError):
    """A weighed-parts CSV, name map or CAD URDF that cannot be used; the message says where."""


@dataclasses.dataclass(frozen=True)
class Tolerances:
    mass: float = 0.01  # relative
    inertia: float = 0.02  # relative, worst direction (see the module docstring)
    com_m: float = 0.002  # distance between CoMs

    def __post_init__(self) -> None:
        for name, value in dataclasses.asdict(self).items():
            if not (isinstance(value, (int, float)) and value >= 0 and not math.isnan(value)):
                raise InputError(f"tolerance {name} = {value!r} must be a number >= 0")


# ----- CAD solids and meshes (cached: building the solids is the slow part) -------------------------

@functools.lru_cache(maxsize=4)
def cad_parts(design: Design) -> dict:
    """`leg_parts(design, with_solids=True)`, built once per design and process."""
    from geometry.parts import leg_parts

    return leg_parts(design, with_solids=True)


@functools.lru_cache(maxsize=4)
def cad_meshes(design: Design) -> dict:
    """part -> (mesh of the solid, mesh of its infill core or None), mm, tessellated by `mesh_of`."""
    from geometry.solids import PartSolid
    from printable.export import mesh_of

    out = {}
    for name, part in cad_parts(design).items():
        core = part.solid.core
        core_mesh = None if core is None else mesh_of(dataclasses.replace(part, solid=PartSolid(core, None)))
        out[name] = (mesh_of(part), core_mesh)
    return out


def _mesh_unit_moments(mesh, what: str) -> Moments:
    """Unit-density moments of a mesh in mm, in SI (m³, m⁴, m⁵)."""
    m = mesh_moments(mesh, 1.0, what)
    return Moments(m.mass * 1e-9, m.first * 1e-12, m.second * 1e-15)


def mesh_part_moments(design: Design, spec: RobotSpec | None = None) -> dict[str, Moments]:
    """Printed moments of every part from its meshes: ρ·(S_mesh − (1 − f)·C_mesh), part frame, SI."""
    spec = spec or design.robot_spec()
    infill = spec.print_settings.infill
    out = {}
    for name, (solid, core) in cad_meshes(design).items():
        density = spec.materials[spec.parts_mm[name]["material"]]
        s = _mesh_unit_moments(solid, f"{name} mesh")
        c = _mesh_unit_moments(core, f"{name} core mesh") if core is not None else None
        out[name] = printed_moments(s, c, density, infill)
    return out


def composed_bodies(part_moments: dict[str, Moments], design: Design,
                    spec: RobotSpec | None = None) -> dict[str, MassProps]:
    """Every body of the robot from per-part printed moments, composed by `params.body_moments`."""
    from geometry.parts import BatchParts
    from mjcf_builder.params import body_moments

    spec = spec or design.robot_spec()
    d = design.as_vector()[None]
    mass, first, second, present = {}, {}, {}, {}
    for kind in CATALOGUE:
        m = part_moments.get(kind.name)
        present[kind.name] = np.array([m is not None])
        mass[kind.name] = np.array([m.mass if m is not None else 0.0])
        first[kind.name] = (m.first if m is not None else np.zeros(3))[None].astype(np.float64)
        second[kind.name] = (m.second if m is not None else np.zeros((3, 3)))[None].astype(np.float64)
    bp = BatchParts(d, frame_points(LegLengths.of_vectors(d, spec), spec), mass, first, second, present)
    return {name: Moments(float(m[0][0]), m[1][0], m[2][0]).props(name)
            for name, m in body_moments(bp, spec).items()}


def cad_bodies(design: Design) -> dict[str, MassProps]:
    return composed_bodies({n: p.moments for n, p in cad_parts(design).items()}, design)


def mesh_bodies(design: Design) -> dict[str, MassProps]:
    return composed_bodies(mesh_part_moments(design), design)


def mjcf_bodies(design: Design) -> dict[str, MassProps]:
    from mjcf_builder.build import compile_model
    from mjcf_builder.urdf import inertia_tensor

    m = compile_model(design)
    return {m.body(b).name: MassProps(float(m.body_mass[b]), m.body_ipos[b].copy(), inertia_tensor(m, b))
            for b in range(1, m.nbody)}


# ----- the user's CAD URDF ------------------------------------------------------------------------

def all_bodies() -> list[str]:
    return [names.TORSO] + [names.body(leg, p) for leg in names.LEGS for p in names.LEG_BODIES]


def default_name_map() -> dict[str, str]:
    """Our body -> link name in `dogger urdf`'s own URDF (the same names)."""
    from mjcf_builder.urdf import link_name

    return {b: link_name(b) for b in all_bodies()}


def read_name_map(path: Path) -> dict[str, str]:
    """A TOML `[links]` table `our_body = "their_link"` (\"\" = not in their export), over the default."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read name map {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: malformed TOML: {exc}") from None
    links = raw.get("links")
    if not isinstance(links, dict):
        raise InputError(f'{path}: needs a [links] table of our_body = "their_link" entries')
    extra = sorted(set(raw) - {"links"})
    if extra:
        raise InputError(f"{path}: unknown table(s) {', '.join(extra)}; only [links] is read")
    known = default_name_map()
    unknown = sorted(set(links) - set(known))
    if unknown:
        raise InputError(f"{path}: [links] names unknown bodies {', '.join(unknown)}; "
                         f"our bodies: {', '.join(known)}")
    for k, v in links.items():
        if not isinstance(v, str):
            raise InputError(f'{path}: [links] {k} = {v!r} must be a link name in quotes ("" to skip)')
    return known | links


def read_urdf_bodies(path: Path, bodies: list[str],
                     name_map: dict[str, str]) -> tuple[dict[str, MassProps], float]:
    """Mass properties of their links mapped onto `bodies` (in their link frames), and their total mass."""
    import logging

    import yourdfpy

    import xml.etree.ElementTree as ET

    path = Path(path)
    if not path.is_file():
        raise InputError(f"--cad-urdf {path}: no such file")
    try:  # a clear message for a file that is not XML at all, before yourdfpy sees it
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"--cad-urdf {path}: not XML ({exc})") from None
    except OSError as exc:
        raise InputError(f"--cad-urdf {path}: {exc.strerror}") from None
    if root.tag != "robot":
        raise InputError(f"--cad-urdf {path}: the root element is <{root.tag}>, a URDF has <robot>")
    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)  # yourdfpy logs and goes on; we refuse below instead
    try:
        robot = yourdfpy.URDF.load(str(path), build_scene_graph=False, build_collision_scene_graph=False,
                                   load_meshes=False, load_collision_meshes=False)
    except Exception as exc:  # noqa: BLE001  (lxml, yourdfpy and OS errors alike)
        raise InputError(f"--cad-urdf {path}: not a readable URDF: {exc}") from None
    finally:
        log.setLevel(level)
    links = robot.link_map
    out = {}
    for body in bodies:
        theirs = name_map.get(body, body)
        if theirs == "":
            continue
        if theirs not in links:
            listed = ", ".join(sorted(links)[:40]) + (" ..." if len(links) > 40 else "")
            raise InputError(
                f"--cad-urdf {path.name} has no link {theirs!r} for our body {body}; its links: {listed}. "
                f'Map it in a --name-map TOML: [links] {body} = "<their link>" ("" to skip it)')
        inertial = links[theirs].inertial
        if inertial is None or inertial.mass is None or inertial.inertia is None:
            raise InputError(f"--cad-urdf {path.name}: link {theirs!r} (our {body}) has no <inertial>")
        origin = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin, dtype=np.float64)
        r = origin[:3, :3]
        inertia = np.asarray(inertial.inertia, dtype=np.float64)
        check_physical(float(inertial.mass), inertia, origin, f"--cad-urdf {path.name}: link {theirs!r} (our {body})")
        inertia = r @ inertia @ r.T
        out[body] = MassProps(float(inertial.mass), origin[:3, 3].copy(), 0.5 * (inertia + inertia.T))
    total = sum(float(l.inertial.mass) for l in links.values() if l.inertial is not None and l.inertial.mass)
    return out, total


def check_physical(mass: float, inertia: np.ndarray, origin: np.ndarray, where: str) -> None:
    """Refuse a mass and inertia no rigid body can have: NaN/inf, mass ≤ 0, a tensor that is not
    symmetric positive definite, or principal moments that break the triangle inequality."""
    if not (np.isfinite(mass) and np.all(np.isfinite(inertia)) and np.all(np.isfinite(origin))):
        raise InputError(f"{where}: <inertial> has a value that is not a finite number")
    if not mass > 0:
        raise InputError(f"{where}: mass {mass!r} kg must be positive")
    if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-12 * max(np.abs(inertia).max(), 1e-30)):
        raise InputError(f"{where}: the inertia tensor is not symmetric")
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if not moments[0] > 0:
        raise InputError(f"{where}: the inertia tensor is not positive definite "
                         f"(principal moments {', '.join(f'{v:.4g}' for v in moments)} kg·m²)")
    a, b, c = moments  # ascending: only c ≤ a + b can fail
    if c > (a + b) * (1 + 1e-9):
        raise InputError(f"{where}: principal moments {a:.4g}, {b:.4g}, {c:.4g} kg·m² break the triangle "
                         f"inequality ({c:.4g} > {a:.4g} + {b:.4g}): no rigid body has them")


def principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (ascending) and axes (columns) of a symmetric tensor."""
    return np.linalg.eigh(0.5 * (inertia + inertia.T))


def inertia_errors(inertia: np.ndarray, ref: np.ndarray) -> dict:
    """How `inertia` differs from `ref` (both about the CoM, same axes).

    worst: max |μ − 1| over the eigenvalues μ of ref^(-1/2) · inertia · ref^(-1/2) (the pass/fail
    figure); principal: relative error of each principal moment, ascending; axes_deg: the largest
    angle between corresponding principal axes, over the axes whose moment is distinct from the
    others by more than 1 % (None when none is: the axes are not defined); frobenius: ‖ΔI‖_F / ‖I‖_F.
    """
    lam, vec = principal(ref)
    half = vec @ np.diag(1.0 / np.sqrt(lam)) @ vec.T
    mu = np.linalg.eigvalsh(half @ (0.5 * (inertia + inertia.T)) @ half)
    theirs, their_vec = principal(inertia)
    angles = []
    for i in range(3):
        others = [lam[j] for j in range(3) if j != i]
        if min(abs(lam[i] - o) for o in others) > 0.01 * lam[i]:
            cos = min(1.0, abs(float(vec[:, i] @ their_vec[:, i])))
            angles.append(math.degrees(math.acos(cos)))
    return {"worst": float(np.abs(mu - 1.0).max()), "principal": ((theirs - lam) / lam).tolist(),
            "axes_deg": max(angles) if angles else None,
            "frobenius": float(np.linalg.norm(inertia - ref) / np.linalg.norm(ref))}


# ----- weighed parts ------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Weighed:
    part: str
    mass_g: float  # of all `count` pieces weighed together
    count: int
    line: int

    @property
    def per_piece_g(self) -> float:
        return self.mass_g / self.count


CSV_COLUMNS = ("part", "mass_g", "count")


def read_weighed(path: Path, known_parts: list[str]) -> list[Weighed]:
    """A CSV with a header `part,mass_g[,count]` (`;` also accepted; `#` lines are comments).

    mass_g is the scale reading for `count` pieces (default 1) of one printed part. Every problem is
    refused with its line and column.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    lines = text.splitlines()
    content = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not content:
        raise InputError(f"{path}: empty; expected a header line `part,mass_g[,count]` and one line per part")
    first = content[0][1]
    delimiter = ";" if ";" in first and "," not in first else ","
    rows = []
    try:
        for lineno, ln in content:
            rows.append((lineno, next(csv.reader([ln], delimiter=delimiter, strict=True))))
    except csv.Error as exc:
        raise InputError(f"{path} line {lineno}: {exc}") from None
    header_line, header = rows[0]
    header = [h.strip().lower() for h in header]
    where = f"{path} line {header_line}"
    for col, h in enumerate(header, 1):
        if h not in CSV_COLUMNS:
            raise InputError(f"{where}, column {col}: unknown column {h!r}; "
                             "the header is part,mass_g[,count]")
    for need in ("part", "mass_g"):
        if need not in header:
            raise InputError(f"{where}: the header has no {need!r} column; expected part,mass_g[,count]")
    if len(set(header)) != len(header):
        raise InputError(f"{where}: a column is named twice in the header {','.join(header)}")
    out: dict[str, Weighed] = {}
    for lineno, cells in rows[1:]:
        where = f"{path} line {lineno}"
        if len(cells) == len(header) - 1 and header[-1] == "count":
            cells = [*cells, ""]  # the optional count left out: 1 piece
        if len(cells) != len(header):
            raise InputError(f"{where}: {len(cells)} column(s), "
                             f"the header has {len(header)} ({','.join(header)})")
        row = {h: c.strip() for h, c in zip(header, cells)}
        col = {h: i + 1 for i, h in enumerate(header)}
        part = row["part"]
        if part not in known_parts:
            raise InputError(f"{where}, column {col['part']} (part): unknown part {part!r}; "
                             f"this design's printed parts: {', '.join(known_parts)}")
        if part in out:
            raise InputError(f"{where}, column {col['part']} (part): {part} is listed twice "
                             f"(first on line {out[part].line}); weigh several pieces as one line with count")
        try:
            mass = float(row["mass_g"])
        except ValueError:
            mass = float("nan")
        if not (math.isfinite(mass) and mass > 0):
            raise InputError(f"{where}, column {col['mass_g']} (mass_g): {row['mass_g']!r} is not a positive "
                             "number of grams")
        count = 1
        if "count" in row:
            try:
                count = int(row["count"]) if row["count"] else 1
            except ValueError:
                count = 0
            if count < 1:
                raise InputError(f"{where}, column {col['count']} (count): {row['count']!r} is not a whole "
                                 "number of pieces >= 1")
        out[part] = Weighed(part, mass, count, lineno)
    if not out:
        raise InputError(f"{path}: a header but no parts")
    return list(out.values())


@dataclasses.dataclass(frozen=True)
class PrintedParts:
    """Weighed parts for building the model as printed (`dogger mjcf|urdf|bundle --weighed`)."""

    source: str  # the CSV's path as given
    rows: list[dict]  # part, count, weighed_g (per piece), model_g (nominal printed), ratio

    @property
    def kg(self) -> dict[str, float]:
        """part -> kg per piece, for `build(weighed_kg=...)`."""
        return {r["part"]: r["weighed_g"] * 1e-3 for r in self.rows}

    def to_dict(self) -> dict:
        return {"csv": self.source, "parts": self.rows}

    def markdown(self) -> str:
        lines = ["| part | pieces weighed | weighed g (per piece) | nominal model g | weighed / nominal |",
                 "|---|---|---|---|---|"]
        lines += [f"| {r['part']} | {r['count']} | {r['weighed_g']:.2f} | {r['model_g']:.2f} | {r['ratio']:.3f} |"
                  for r in self.rows]
        return "\n".join(lines)


def printed_parts(design: Design, path: Path) -> PrintedParts:
    """Read a weighed-parts CSV (as `read_weighed`) for the model of the parts as printed: each
    part's mass per piece beside the nominal model's. Refuses a part this design does not have."""
    from geometry.parts import batch_parts

    known = [k.name for k in parts_for(design)]
    bp = batch_parts(design.as_vector()[None])
    rows = []
    for w in read_weighed(path, known):
        model_g = float(bp.mass[w.part][0]) * 1e3
        rows.append({"part": w.part, "count": w.count, "weighed_g": w.per_piece_g, "model_g": model_g,
                     "ratio": w.per_piece_g / model_g})
    return PrintedParts(str(path), rows)


# ----- the comparison -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Row:
    body: str
    source: str
    props: MassProps | None  # None for the total row (mass only)
    mass: float
    d_mass: float | None  # relative, vs the reference; None on the reference row
    d_com: float | None  # m
    d_inertia: float | None  # relative, worst direction (inertia_errors()["worst"])
    ok: bool
    inertia_detail: dict | None = None  # inertia_errors(): principal moments, axes, Frobenius

    def to_dict(self) -> dict:
        detail = self.inertia_detail or {}
        d = {"body": self.body, "source": self.source, "mass_kg": self.mass, "d_mass_rel": self.d_mass,
             "d_com_m": self.d_com, "d_inertia_rel": self.d_inertia,
             "d_principal_moments_rel": detail.get("principal"), "d_principal_axes_deg": detail.get("axes_deg"),
             "d_inertia_rel_frobenius": detail.get("frobenius"), "ok": self.ok}
        if self.props is not None:
            d |= {"com_m": self.props.com.tolist(), "inertia_kg_m2": self.props.inertia.tolist()}
        return d


@dataclasses.dataclass(frozen=True)
class WeighedRow:
    part: str
    count: int
    measured_g: float  # per piece
    model_g: float  # printed (print-aware), CAD
    solid_g: float  # the same solid at 100 % infill
    line: int

    @property
    def ratio(self) -> float:
        return self.measured_g / self.model_g

    def to_dict(self) -> dict:
        return dataclasses.asdict(self) | {"ratio": self.ratio}


@dataclasses.dataclass(frozen=True)
class Report:
    design: Design
    bodies: list[str]
    sources: list[str]
    rows: list[Row]
    tolerances: Tolerances
    weighed: list[WeighedRow]
    cad_urdf: str | None

    @property
    def failures(self) -> list[Row]:
        return [r for r in self.rows if not r.ok]

    @property
    def ok(self) -> bool:
        return not self.failures

    def failure_text(self, r: Row) -> str:
        t = self.tolerances
        bits = []
        if abs(r.d_mass) > t.mass:
            bits.append(f"mass {r.d_mass * 100:+.2f} % (limit {t.mass * 100:g} %)")
        if r.d_inertia is not None and r.d_inertia > t.inertia:
            moments = ", ".join(f"{v * 100:+.2f}" for v in r.inertia_detail["principal"])
            axes = r.inertia_detail["axes_deg"]
            bits.append(f"inertia {r.d_inertia * 100:.2f} % in its worst direction (limit {t.inertia * 100:g} %; "
                        f"principal moments {moments} %" + ("" if axes is None else f", axes {axes:.1f}°") + ")")
        if r.d_com is not None and r.d_com > t.com_m:
            bits.append(f"CoM {r.d_com * 1e3:.2f} mm (limit {t.com_m * 1e3:g} mm)")
        return f"{r.body} [{r.source} vs {REFERENCE}]: " + ", ".join(bits)

    def to_dict(self) -> dict:
        return {"design": self.design.as_dict(), "label": self.design.label(), "reference": REFERENCE,
                "sources": self.sources, "tolerances": dataclasses.asdict(self.tolerances),
                "cad_urdf": self.cad_urdf, "ok": self.ok, "rows": [r.to_dict() for r in self.rows],
                "failures": [self.failure_text(r) for r in self.failures],
                "weighed": [w.to_dict() for w in self.weighed]}


def _compare(body: str, source: str, p: MassProps, ref: MassProps, tol: Tolerances) -> Row:
    d_mass = (p.mass - ref.mass) / ref.mass
    d_com = float(np.linalg.norm(p.com - ref.com))
    detail = inertia_errors(p.inertia, ref.inertia)
    d_inertia = detail["worst"]
    ok = abs(d_mass) <= tol.mass and d_inertia <= tol.inertia and d_com <= tol.com_m
    return Row(body, source, p, p.mass, d_mass, d_com, d_inertia, ok, detail)


def legs_option(text: str) -> tuple[str, ...]:
    key = text.strip().upper()
    if key == "ALL":
        return names.LEGS
    legs = tuple(k.strip() for k in key.split(",") if k.strip())
    bad = [k for k in legs if k not in names.LEGS]
    if bad or not legs:
        raise InputError(f"--leg {text!r}: give one or more of {', '.join(names.LEGS)} "
                         "(comma-separated) or all")
    return legs


def report_bodies(legs: tuple[str, ...]) -> list[str]:
    """The torso, the four hips (they carry the motors: most of a leg's mass), the other bodies of `legs`."""
    hips = [names.body(leg, "hip") for leg in names.LEGS]
    rest = [names.body(leg, p) for leg in legs for p in names.LEG_BODIES if p != "hip"]
    return [names.TORSO] + hips + rest


def run_check(design: Design, *, legs: tuple[str, ...] = names.LEGS, weighed: Path | None = None,
              cad_urdf: Path | None = None, name_map: Path | None = None,
              tolerances: Tolerances | None = None) -> Report:
    """Compare every source for the torso, the hips and the bodies of `legs`; see the module docstring."""
    tol = tolerances or Tolerances()
    bodies = report_bodies(legs)
    # Inputs first: a bad file is refused before the slow CAD work.
    if name_map is not None and cad_urdf is None:
        raise InputError("--name-map maps the links of a --cad-urdf; give the URDF too")
    mapping = read_name_map(name_map) if name_map is not None else default_name_map()
    known_parts = [k.name for k in parts_for(design)]
    weighed_rows = read_weighed(weighed, known_parts) if weighed is not None else []
    theirs, their_total = read_urdf_bodies(cad_urdf, bodies, mapping) if cad_urdf is not None else ({}, None)

    sources = {"CAD": cad_bodies(design), "mesh": mesh_bodies(design), "MJCF": mjcf_bodies(design)}
    totals = {k: sum(p.mass for p in v.values()) for k, v in sources.items()}
    if cad_urdf is not None:
        sources["CAD URDF"], totals["CAD URDF"] = theirs, their_total
    rows = []
    for body in bodies:
        ref = sources[REFERENCE][body]
        rows.append(Row(body, REFERENCE, ref, ref.mass, None, None, None, True))
        for name, values in sources.items():
            if name != REFERENCE and body in values:
                rows.append(_compare(body, name, values[body], ref, tol))
    ref_total = totals[REFERENCE]
    rows.append(Row(TOTAL, REFERENCE, None, ref_total, None, None, None, True))
    for name, total in totals.items():
        if name != REFERENCE:
            d = (total - ref_total) / ref_total
            rows.append(Row(TOTAL, name, None, total, d, None, None, abs(d) <= tol.mass))

    parts = cad_parts(design)
    wrows = [WeighedRow(w.part, w.count, w.per_piece_g, parts[w.part].moments.mass * 1e3,
                        parts[w.part].solid_mass * 1e3, w.line) for w in weighed_rows]
    return Report(design, bodies, list(sources), rows, tol, wrows, str(cad_urdf) if cad_urdf else None)


# ----- rich output --------------------------------------------------------------------------------

def _fixed(value: float, digits: int, sign: bool = False) -> str:
    """A fixed-point number without a '-0.00' for rounding noise."""
    text = f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"
    return text.replace("-", "").replace("+", "") if float(text) == 0 else text


def render(report: Report, console) -> None:
    from rich.markup import escape
    from rich.table import Table

    t = report.tolerances
    d = report.design
    table = Table(title=f"inertia-check {d.label()}: each source vs the {REFERENCE} solids "
                        f"(mass ±{t.mass * 100:g} %, inertia ±{t.inertia * 100:g} % in its worst direction, "
                        f"CoM {t.com_m * 1e3:g} mm)", title_justify="left")
    for col, justify in (("body", "left"), ("source", "left"), ("mass g", "right"), ("Δ mass", "right"),
                         ("CoM x, y, z mm", "right"), ("Δ CoM mm", "right"),
                         ("principal moments kg·m²", "right"), ("Δ I", "right"), ("", "left")):
        table.add_column(col, justify=justify, no_wrap=col in ("body", "source"))
    rows = report.rows
    for i, r in enumerate(rows):
        last = i + 1 == len(rows) or rows[i + 1].body != r.body
        mark = "" if r.source == REFERENCE else ("[green]ok[/]" if r.ok else "[bold red]FAIL[/]")
        com = inertia = "" if r.props is None else None
        if r.props is not None:
            com = ", ".join(_fixed(v * 1e3, 2) for v in r.props.com)
            inertia = ", ".join(f"{v:.4e}" for v in principal(r.props.inertia)[0])
        red = lambda s, bad: f"[red]{s}[/]" if bad else s  # noqa: E731
        table.add_row(
            r.body if (i == 0 or rows[i - 1].body != r.body) else "", r.source, f"{r.mass * 1e3:.2f}",
            "ref" if r.d_mass is None else red(_fixed(r.d_mass * 100, 3, True) + " %",
                                               abs(r.d_mass) > t.mass),
            com, "" if r.d_com is None else red(f"{r.d_com * 1e3:.3f}", r.d_com > t.com_m),
            inertia,
            "" if r.d_inertia is None else red(f"{r.d_inertia * 100:.3f} %", r.d_inertia > t.inertia),
            mark, end_section=last)
    console.print(table)
    console.print("torso and hips carry bought parts only (the spec's items, boxes of their size): the "
                  "same in CAD, mesh and MJCF. CoM and inertia in body axes, inertia about the CoM.",
                  style="dim")
    if report.weighed:
        w = Table(title="weighed printed parts vs the model (per piece; model = CAD solid, "
                        "print-aware density)", title_justify="left")
        for col in ("part", "pieces weighed", "measured g", "model g", "solid g (100 %)", "measured / model"):
            w.add_column(col, justify="left" if col == "part" else "right")
        for r in report.weighed:
            w.add_row(r.part, str(r.count), f"{r.measured_g:.2f}", f"{r.model_g:.2f}", f"{r.solid_g:.2f}",
                      f"{r.ratio:.3f}")
        console.print(w)
    if report.ok:
        console.print(f"[green]ok[/]: {len(report.bodies)} bodies and the total mass agree across "
                      f"{', '.join(report.sources)}")
    else:
        for r in report.failures:
            console.print(f"[bold red]FAIL[/] {escape(report.failure_text(r))}")
