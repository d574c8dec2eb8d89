"""Design spaces: which numbers a design has, their bounds, and what each drives in the robot spec.

A design space is a TOML file (docs/design_spaces.md): a `[space]` table (name, description), one
`[[parameters]]` entry per number of the design vector, in vector order, optional `[[constraints]]`
(linear inequalities over the parameters) and optional `[designs]` (named points of the space). The
thesis's space, `geometry/spaces/thesis.toml`, is the default of every stage.

Each parameter drives one or more fields of the robot spec (`geometry/data/robot_spec.toml`, addressed
as `section.key`, e.g. `legs.thigh_length`): `{scale = FIELD}` multiplies a spec length by the value,
`{set = FIELD}` sets a spec value to it (in the spec's units: mm, g, rad). Two fields are set by the
design alone and have no entry in the spec file: `spring.wheel_diameter` (ø, mm) and
`spring.clamp_offset` (o, mm), the PEA of Eq. 1 (`DESIGN_INPUTS`). A parameter may have an `off` value
outside its bounds that switches parts off (ø = 0: no spring, no wheel, no clamp); a value drawn from
the sampling box between `off` and the bounds snaps to the nearer of the two (ø in [0, 5) mm: below
2.5 mm no spring, from 2.5 mm the smallest wheel), as the thesis's optimiser and trainer did.

Everything is validated on load, before anything is built: every refusal is a `DesignSpaceError` of
one line naming the file, the parameter (or constraint) and the rule broken.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import hashlib
import itertools
import json
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from geometry.errors import DesignError, DesignSpaceError

DEFAULT_SPACE = "thesis"
SPACES_DIR = "spaces"  # package data folder of `geometry`
# Spec fields the design sets that the spec file does not hold (the PEA of Eq. 1), with their units.
DESIGN_INPUTS: dict[str, str] = {"spring.wheel_diameter": "mm", "spring.clamp_offset": "mm"}
# The five quantities every stage's physics takes (the thesis's d): the `Design` attribute, the spec
# field it stands for, how it must be driven, and its value when a space does not drive it (the
# nominal robot: spec lengths unscaled, no spring fitted).
CORE: tuple[tuple[str, str, str, float], ...] = (
    ("thigh_scale", "legs.thigh_length", "scale", 1.0),
    ("shank_scale", "legs.shank_length", "scale", 1.0),
    ("foot_scale", "legs.foot_length", "scale", 1.0),
    ("wheel_diameter_mm", "spring.wheel_diameter", "set", 0.0),
    ("spring_offset_mm", "spring.clamp_offset", "set", 0.0),
)
CORE_FIELDS: tuple[str, ...] = tuple(c[0] for c in CORE)
CORE_DEFAULTS: dict[str, float] = {c[0]: c[3] for c in CORE}
_CORE_BY_TARGET = {c[1]: c for c in CORE}

_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_SPACE_KEYS = {"space", "parameters", "constraints", "designs"}
# How the policy observes a design (`[space] observation`): "box", each value mapped by the sampling box
# to (value - box_low) / (box_high - box_low), so the box's corners are 0 and 1 (an off value below
# the bounds is the box's low edge: ø = 0 observes 0, ø = 5 mm 0.1); "raw", the values in their units.
OBSERVATIONS = ("box", "raw")
DEFAULT_OBSERVATION = "box"
_PARAMETER_KEYS = ("name", "symbol", "unit", "low", "high", "nominal", "resolution", "off", "off_label",
                   "removes", "drives", "format", "description")
_REQUIRED = ("name", "symbol", "unit", "low", "high", "nominal", "drives")
_CONSTRAINT_KEYS = ("name", "expr", "min", "max", "description")
# Values within this fraction of a parameter's span count as on a bound, on a resolution grid point or
# on a constraint's limit: what float arithmetic of a TOML number can miss by.
_TOL = 1e-9


@dataclasses.dataclass(frozen=True)
class Drive:
    """What a parameter does to the robot spec: `kind` "scale" (a factor on a spec length) or "set"."""

    kind: str
    target: str

    def text(self) -> str:
        return f'{{{self.kind} = "{self.target}"}}'


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One number of the design vector (see the module docstring for the fields' meaning)."""

    name: str
    symbol: str
    unit: str
    low: float
    high: float
    nominal: float
    drives: tuple[Drive, ...]
    resolution: float | None = None
    off: float | None = None
    off_label: str = "off"
    removes: tuple[str, ...] = ()
    format: str = "g"
    description: str = ""

    @property
    def box_low(self) -> float:
        """The sampling box's lower edge: `off` where it lies below the bounds, else `low`."""
        return self.off if self.off is not None else self.low

    @property
    def box_high(self) -> float:
        return self.high

    @property
    def core_field(self) -> str | None:
        """The `Design` attribute (one of CORE_FIELDS) this parameter sets, if any."""
        for d in self.drives:
            if d.target in _CORE_BY_TARGET:
                return _CORE_BY_TARGET[d.target][0]
        return None

    def show(self, x: float) -> str:
        return format(x, self.format)

    def range_text(self) -> str:
        """'0.70 to 1.30', '0 (no spring) or 5 to 50 mm', '0 to 10 mm'."""
        text = f"{self.show(self.low)} to {self.show(self.high)}"
        if self.resolution is not None:
            text += f" in steps of {self.show(self.resolution)}"
        if self.off is not None:
            text = f"{self.show(self.off)} ({self.off_label}) or {text}"
        return f"{text} {self.unit}" if self.unit else text

    def allows(self, x: float) -> bool:
        if self.off is not None and x == self.off:
            return True
        if not self.low <= x <= self.high:
            return False
        return self.resolution is None or self._on_grid(x)

    def _on_grid(self, x: float) -> bool:
        steps = (x - self.low) / self.resolution
        return abs(steps - round(steps)) <= _TOL * max(1.0, abs(steps))

    def check(self, value: object) -> float:
        """`value` as a float, or a DesignError naming the parameter, the value and the allowed range."""
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise DesignError(f"{self.name} ({self.symbol}) must be a number, got {value!r}; "
                              f"allowed: {self.range_text()}", field=self.name)
        x = float(value)
        if not math.isfinite(x):
            raise DesignError(f"{self.name} ({self.symbol}) = {x} is not finite; allowed: {self.range_text()}",
                              field=self.name)
        if not self.allows(x):
            what = "is out of range" if (x < self.low or x > self.high) else "is not on the resolution grid"
            raise DesignError(f"{self.name} ({self.symbol}) = {x:g} {what}; allowed: {self.range_text()}",
                              field=self.name)
        return x

    def snap(self, x):
        """A point of the sampling box onto the allowed set (scalars or arrays): between `off` and
        `low` the nearer of the two, then onto the resolution grid."""
        v = np.asarray(x, dtype=np.float64)
        if self.resolution is not None:
            on = self.low + np.round((v - self.low) / self.resolution) * self.resolution
            v = np.minimum(np.maximum(on, self.low), self.high)
        if self.off is not None:
            v = np.where(np.asarray(x, dtype=np.float64) < (self.off + self.low) / 2.0, self.off,
                         np.maximum(v, self.low))
        return float(v) if v.ndim == 0 else v

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "symbol": self.symbol, "unit": self.unit, "low": self.low, "high": self.high,
                "nominal": self.nominal, "resolution": self.resolution, "off": self.off,
                "off_label": self.off_label if self.off is not None else None, "removes": list(self.removes),
                "drives": [{d.kind: d.target} for d in self.drives], "format": self.format}


@dataclasses.dataclass(frozen=True)
class Constraint:
    """min ≤ Σ coefficient · parameter ≤ max (either side may be absent)."""

    name: str
    terms: tuple[tuple[str, float], ...]
    min: float | None = None
    max: float | None = None
    description: str = ""

    @property
    def parameters(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.terms)

    def value(self, values: Mapping[str, float]) -> float:
        return float(sum(c * values[n] for n, c in self.terms))

    def holds(self, values: Mapping[str, float]) -> bool:
        v = self.value(values)
        ok_max = self.max is None or v <= self.max + _TOL * (1.0 + abs(self.max))
        ok_min = self.min is None or v >= self.min - _TOL * (1.0 + abs(self.min))
        return ok_max and ok_min

    def expression(self, symbols: Mapping[str, str] | None = None) -> str:
        out = ""
        for i, (n, c) in enumerate(self.terms):
            name = (symbols or {}).get(n, n)
            sign = "-" if c < 0 else "+"
            mag = abs(c)
            term = name if mag == 1.0 else f"{mag:g}·{name}"
            out += (f"-{term}" if sign == "-" else term) if i == 0 else f" {sign} {term}"
        return out

    def text(self, symbols: Mapping[str, str] | None = None) -> str:
        e = self.expression(symbols)
        if self.min is not None and self.max is not None:
            return f"{self.min:g} ≤ {e} ≤ {self.max:g}"
        return f"{e} ≤ {self.max:g}" if self.max is not None else f"{e} ≥ {self.min:g}"

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "expr": dict(self.terms), "min": self.min, "max": self.max}


@dataclasses.dataclass(frozen=True, eq=False)
class DesignSpace:
    """A validated design space. Equal (and hashed) by `sha256`, the digest of its canonical content:
    everything that changes what a design vector means or how it is shown (names, order, symbols,
    units, bounds, nominal, resolution, off values, drives, constraints, named designs); not the
    free-text descriptions, nor comments or layout of the file."""

    name: str
    description: str
    file: str
    parameters: tuple[Parameter, ...]
    constraints: tuple[Constraint, ...]
    designs: tuple[tuple[str, tuple[float, ...]], ...]
    sha256: str
    checks: tuple[str, ...] = ()  # what loading verified, for `dogger space show`
    observation: str = DEFAULT_OBSERVATION  # how the policy observes a design (OBSERVATIONS)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, DesignSpace) and other.sha256 == self.sha256

    def __hash__(self) -> int:
        return hash(self.sha256)

    def __repr__(self) -> str:
        return f"DesignSpace({self.name!r}, {self.file!r}, sha256={self.sha256[:12]})"

    # ----- views -----------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def symbols(self) -> dict[str, str]:
        return {p.name: p.symbol for p in self.parameters}

    @property
    def dimension(self) -> int:
        return len(self.parameters)

    @property
    def box_low(self) -> np.ndarray:
        """Lower edges of the sampling box (float64, vector order; ø's edge is its off value 0)."""
        return np.array([p.box_low for p in self.parameters], dtype=np.float64)

    @property
    def box_high(self) -> np.ndarray:
        return np.array([p.box_high for p in self.parameters], dtype=np.float64)

    @property
    def nominal(self) -> tuple[float, ...]:
        return tuple(p.nominal for p in self.parameters)

    @property
    def named(self) -> dict[str, tuple[float, ...]]:
        return dict(self.designs)

    @property
    def is_default(self) -> bool:
        return self == default_space()

    @property
    def core_only(self) -> bool:
        """True when every parameter drives one of the five thesis quantities (so a design is fully
        described by `Design.as_vector()`, which the batched model fields take)."""
        return all(p.core_field is not None and len(p.drives) == 1 for p in self.parameters)

    def __getitem__(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(f"design space {self.name} has no parameter {name!r}; parameters: {', '.join(self.names)}")

    def index(self, name: str) -> int:
        return self.names.index(name)

    def vector_text(self) -> str:
        return ",".join(self.symbols.values())

    def record(self) -> dict[str, str]:
        """What manifests, READMEs, checkpoints and bundles record: name, sha256, file."""
        return {"name": self.name, "sha256": self.sha256, "file": self.file}

    def normalise(self, vectors) -> np.ndarray:
        """Space vectors mapped to [0, 1] over the sampling box."""
        return (np.asarray(vectors, dtype=np.float64) - self.box_low) / (self.box_high - self.box_low)

    def observe(self, vectors) -> np.ndarray:
        """The policy's design observation of space vectors (..., dimension), float64: `normalise`d by
        the sampling box ("box"), or the values as they are ("raw"); see OBSERVATIONS."""
        v = np.asarray(vectors, dtype=np.float64)
        return self.normalise(v) if self.observation == "box" else v

    def snap(self, vectors) -> np.ndarray:
        """Points of the sampling box (..., dimension) onto the allowed set (off gaps, grids)."""
        v = np.array(vectors, dtype=np.float64)
        for i, p in enumerate(self.parameters):
            if p.off is not None or p.resolution is not None:
                v[..., i] = p.snap(v[..., i])
        return v

    def core_vectors(self, vectors) -> np.ndarray:
        """Space vectors (B, dimension) as the five thesis quantities (B, 5) [λ1, λ2, λ3, ø, o] that the
        batched model fields and the evaluators take; a quantity the space does not drive stays at the
        nominal robot's value. The thesis's vectors are returned as they are. Refused for a space whose
        parameters drive other spec fields: batched model fields are built on one robot spec."""
        v = np.asarray(vectors, dtype=np.float64)
        if self.is_default:
            return v
        if not self.core_only:
            other = [p.name for p in self.parameters if p.core_field is None or len(p.drives) > 1]
            raise DesignSpaceError(
                f"{self.file}: parameter(s) {', '.join(other)} drive robot-spec fields beyond the five thesis "
                "quantities; batched model fields and evaluators take only those five (build single models)")
        out = np.tile(np.array([CORE_DEFAULTS[f] for f in CORE_FIELDS]), (len(v), 1))
        for i, p in enumerate(self.parameters):
            out[:, CORE_FIELDS.index(p.core_field)] = v[:, i]
        return out

    def evaluated_vectors(self, vectors) -> np.ndarray:
        """What the selection's evaluators take of space vectors (B, dimension): the five thesis
        quantities (B, 5) of a space whose parameters drive only those (`core_vectors`; the thesis's
        vectors as they are), else the space's vectors themselves (the MJX evaluator builds those over
        its policy's space). `from_evaluated` is the inverse."""
        v = np.asarray(vectors, dtype=np.float64)
        return self.core_vectors(v) if self.core_only else v

    def from_evaluated(self, rows) -> np.ndarray:
        """Space vectors (B, dimension) of rows as `evaluated_vectors` gives them; a row whose
        quantities this space does not drive are off the nominal robot's is refused."""
        v = np.asarray(rows, dtype=np.float64)
        width = 5 if self.core_only else self.dimension
        if v.ndim != 2 or v.shape[1] != width:
            raise DesignError(f"designs of design space {self.name} are given as (B, {width}) "
                              f"{'[λ1, λ2, λ3, ø, o]' if width == 5 else self.vector_text()} rows, got shape {v.shape}")
        if self.is_default or not self.core_only:
            return v
        driven = [CORE_FIELDS.index(p.core_field) for p in self.parameters]
        for j, field in enumerate(CORE_FIELDS):
            if j not in driven and np.any(v[:, j] != CORE_DEFAULTS[field]):
                raise DesignError(f"{field} is fixed at {CORE_DEFAULTS[field]:g} in design space {self.name} (no "
                                  f"parameter of it drives this), got {v[v[:, j] != CORE_DEFAULTS[field], j][0]:g}",
                                  field=field)
        return v[:, driven]

    def quantities(self, vectors) -> np.ndarray:
        """Space vectors (B, dimension) as the five thesis quantities (B, 5) [λ1, λ2, λ3, ø, o], for any
        space: a quantity the space does not drive stays at the nominal robot's value. What the other
        parameters set is `spec_values`. (`core_vectors` is this for spaces that drive nothing else.)"""
        v = np.asarray(vectors, dtype=np.float64).reshape(-1, self.dimension)
        if self.is_default:
            return v
        out = np.tile(np.array([CORE_DEFAULTS[f] for f in CORE_FIELDS]), (len(v), 1))
        for i, p in enumerate(self.parameters):
            if p.core_field is not None:
                out[:, CORE_FIELDS.index(p.core_field)] = v[:, i]
        return out

    def spec_values(self, vectors) -> dict[str, np.ndarray]:
        """The robot-spec numbers (`section.key` -> (B,), file units) that space vectors (B, dimension)
        set beyond the five thesis quantities: `Design.spec_overrides` of each row, where a parameter at
        its off value leaves the spec file's own number."""
        from geometry.spec import spec_fields

        v = np.asarray(vectors, dtype=np.float64).reshape(-1, self.dimension)
        out: dict[str, np.ndarray] = {}
        for i, p in enumerate(self.parameters):
            x = v[:, i]
            for d in p.drives:
                if d.target in _CORE_BY_TARGET:
                    continue
                file = spec_fields()[d.target]
                value = x * file if d.kind == "scale" else x.copy()
                out[d.target] = np.where(x == p.off, file, value) if p.off is not None else value
        return out

    def feasible(self, vectors) -> np.ndarray:
        """Boolean mask: which space vectors (..., dimension) satisfy every constraint."""
        v = np.asarray(vectors, dtype=np.float64)
        ok = np.ones(v.shape[:-1], dtype=bool)
        for c in self.constraints:
            value = sum(coef * v[..., self.index(n)] for n, coef in c.terms)
            if c.max is not None:
                ok &= value <= c.max + _TOL * (1.0 + abs(c.max))
            if c.min is not None:
                ok &= value >= c.min - _TOL * (1.0 + abs(c.min))
        return ok

    def check_policy_space(self, record: Mapping[str, Any] | None, what: str) -> None:
        """Refuse (one line) when `record` (a policy's or bundle's space record) is another space.
        No record: a policy written before spaces existed, trained on the thesis's box."""
        name = (record or {}).get("name", DEFAULT_SPACE)
        sha = (record or {}).get("sha256", default_space().sha256 if record is None else None)
        if sha != self.sha256:
            raise DesignSpaceError(
                f"{what} was trained on design space {name} (sha256 {str(sha)[:12]}), not on {self.name} "
                f"(sha256 {self.sha256[:12]}, {self.file}): its designs cannot be given to it")

    def describe(self) -> str:
        """Plain-text table of the space (what `dogger space show` prints)."""
        lines = [f"design space {self.name} ({self.file}), sha256 {self.sha256}"]
        if self.description:
            lines.append(self.description)
        lines.append(f"vector: [{', '.join(self.symbols.values())}]; the policy observes it "
                     f"{_OBSERVATION_TEXT[self.observation]}")
        for p in self.parameters:
            off = f"; {p.show(p.off)} = {p.off_label}" + (f" (no {', '.join(p.removes)})" if p.removes else "") \
                if p.off is not None else ""
            res = f", resolution {p.show(p.resolution)}" if p.resolution is not None else ""
            lines.append(f"  {p.symbol} {p.name} [{p.unit or '-'}]: {p.show(p.low)} to {p.show(p.high)}, "
                         f"nominal {p.show(p.nominal)}{res}{off}; drives {', '.join(d.text() for d in p.drives)}")
        for c in self.constraints:
            lines.append(f"  constraint {c.name}: {c.text(self.symbols)}")
        for n, v in self.designs:
            lines.append(f"  design {n} = [{', '.join(p.show(x) for p, x in zip(self.parameters, v))}]")
        return "\n".join(lines)


# ----- loading ---------------------------------------------------------------------------------
def packaged_spaces() -> tuple[str, ...]:
    """Names of the spaces shipped in `geometry/spaces/`."""
    folder = resources.files("geometry").joinpath(SPACES_DIR)
    return tuple(sorted(p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")))


@functools.cache
def packaged_space(name: str) -> DesignSpace:
    if name not in packaged_spaces():
        raise DesignSpaceError(f"unknown design space {name!r}; shipped: {', '.join(packaged_spaces())}, "
                               "or give the path of a .toml file")
    text = resources.files("geometry").joinpath(f"{SPACES_DIR}/{name}.toml").read_text(encoding="utf-8")
    return parse_space(text, file=f"geometry/{SPACES_DIR}/{name}.toml")


def default_space() -> DesignSpace:
    """The thesis's space (geometry/spaces/thesis.toml)."""
    return packaged_space(DEFAULT_SPACE)


def load_space(source: str | Path | DesignSpace | None = None) -> DesignSpace:
    """A space by shipped name ("thesis"), by file path, or as given; None: the default."""
    if source is None:
        return default_space()
    if isinstance(source, DesignSpace):
        return source
    text = str(source)
    if not text.endswith(".toml") and "/" not in text and "\\" not in text:
        return packaged_space(text)
    path = Path(text)
    try:
        content = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DesignSpaceError(f"{path}: cannot read design space file: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise DesignSpaceError(f"{path}: not a UTF-8 text file") from None
    return parse_space(content, file=str(path))


def space_from_record(record: Mapping[str, Any] | None) -> DesignSpace:
    """The space a manifest/checkpoint/bundle recorded, verified by its sha256. None: the default
    (records written before design spaces existed)."""
    if not record:
        return default_space()
    name, sha, file = record.get("name"), record.get("sha256"), record.get("file", "")
    candidates = []
    if name in packaged_spaces():
        candidates.append(packaged_space(name))
    if file and Path(file).is_file():
        try:
            candidates.append(load_space(file))
        except DesignSpaceError:
            pass
    for space in candidates:
        if space.sha256 == sha:
            return space
    raise DesignSpaceError(f"design space {name} (sha256 {str(sha)[:12]}, {file or 'no file'}) is not here: "
                           "no shipped space or file of that name has that content")


# ----- validation ------------------------------------------------------------------------------
class _Refuse:
    """Builds one-line refusals that name the file (and the parameter or constraint)."""

    def __init__(self, file: str):
        self.file = file

    def __call__(self, message: str, *, parameter: str | None = None, constraint: str | None = None):
        where = f"parameter {parameter}: " if parameter else (f"constraint {constraint}: " if constraint else "")
        return DesignSpaceError(f"{self.file}: {where}{message}", file=self.file, parameter=parameter)


def _number(refuse: _Refuse, table: Mapping, key: str, pname: str | None, *, required: bool = True,
            constraint: str | None = None) -> float | None:
    if key not in table:
        if required:
            raise refuse(f"missing key {key}", parameter=pname, constraint=constraint)
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise refuse(f"{key} = {v!r} must be a finite number", parameter=pname, constraint=constraint)
    return float(v)


def _text(refuse: _Refuse, table: Mapping, key: str, pname: str | None, default: str | None = None) -> str:
    if key not in table:
        if default is None:
            raise refuse(f"missing key {key}", parameter=pname)
        return default
    v = table[key]
    if not isinstance(v, str):
        raise refuse(f"{key} = {v!r} must be a string", parameter=pname)
    return v


def _drives(refuse: _Refuse, raw: object, p: str, unit: str,
            spec_fields: Mapping[str, float | None]) -> tuple[Drive, ...]:
    tables = raw if isinstance(raw, list) else [raw]
    shape = 'drives must be {scale = "<spec field>"} or {set = "<spec field>"} (or a list of them)'
    if not tables:
        raise refuse(f"{shape}, got []", parameter=p)
    out = []
    for t in tables:
        if not isinstance(t, dict) or len(t) != 1 or next(iter(t)) not in ("scale", "set") \
                or not isinstance(next(iter(t.values())), str):
            raise refuse(f"{shape}, got {t!r}", parameter=p)
        kind, target = next(iter(t.items()))
        if target not in spec_fields:
            near = difflib.get_close_matches(target, list(spec_fields), n=1)
            hint = f" (did you mean {near[0]}?)" if near else ""
            raise refuse(f"drives unknown spec field {target!r}{hint}: robot_spec.toml has no such number",
                         parameter=p)
        core = _CORE_BY_TARGET.get(target)
        if core is not None and core[2] != kind:
            how = "as a scale of its nominal length" if core[2] == "scale" else "as a value the design sets"
            raise refuse(f"{target} is taken {how} by every stage: write {{{core[2]} = \"{target}\"}}", parameter=p)
        if kind == "scale":
            nominal = spec_fields[target]
            if nominal is None or not nominal > 0:
                raise refuse(f"{{scale = \"{target}\"}} needs a positive spec length; {target} = {nominal!r}",
                             parameter=p)
            if unit:
                raise refuse(f"a scale is a factor of the spec length: unit must be \"\", got {unit!r}", parameter=p)
        elif target in DESIGN_INPUTS and unit != DESIGN_INPUTS[target]:
            raise refuse(f"{target} is in {DESIGN_INPUTS[target]}: unit must be {DESIGN_INPUTS[target]!r}, "
                         f"got {unit!r}", parameter=p)
        out.append(Drive(kind, target))
    targets = [d.target for d in out]
    if len(set(targets)) != len(targets):
        raise refuse(f"drives {targets} names one spec field twice", parameter=p)
    return tuple(out)


def _parameter(refuse: _Refuse, i: int, t: object, spec_fields, parts: tuple[str, ...]) -> Parameter:
    if not isinstance(t, dict):
        raise refuse(f"parameters[{i}] must be a table, got {t!r}")
    name = t.get("name")
    if not isinstance(name, str):
        raise refuse(f"parameters[{i}]: missing key name (a string)" if name is None
                     else f"parameters[{i}]: name = {name!r} must be a string")
    if not _NAME.match(name):
        raise refuse(f"name {name!r} must be a lower-case identifier (a-z, 0-9, _; a letter first)")
    if name == "space":
        raise refuse("name 'space' is reserved (design text `space=FILE,...` picks the space)", parameter=name)
    unknown = sorted(set(t) - set(_PARAMETER_KEYS))
    if unknown:
        raise refuse(f"unknown key(s) {', '.join(unknown)}; keys: {', '.join(_PARAMETER_KEYS)}", parameter=name)
    for key in _REQUIRED:
        if key not in t:
            raise refuse(f"missing key {key}", parameter=name)
    symbol = _text(refuse, t, "symbol", name)
    if not symbol.strip():
        raise refuse("symbol must not be empty", parameter=name)
    unit = _text(refuse, t, "unit", name)
    low, high = _number(refuse, t, "low", name), _number(refuse, t, "high", name)
    nominal = _number(refuse, t, "nominal", name)
    fmt = _text(refuse, t, "format", name, "g")
    try:
        format(1.5, fmt)
    except (ValueError, TypeError):
        raise refuse(f"format = {fmt!r} is not a number format (e.g. \".2f\", \"g\")", parameter=name) from None
    show = lambda x: format(x, fmt)  # noqa: E731
    if low == high:
        raise refuse(f"empty bounds: low = high = {show(low)}; a value that does not vary belongs in the "
                     "robot spec, not in the design space", parameter=name)
    if low > high:
        raise refuse(f"inverted bounds: low = {show(low)} > high = {show(high)}", parameter=name)
    resolution = _number(refuse, t, "resolution", name, required=False)
    if resolution is not None:
        if not resolution > 0:
            raise refuse(f"resolution = {resolution:g} must be positive", parameter=name)
        steps = (high - low) / resolution
        if abs(steps - round(steps)) > _TOL * max(1.0, steps):
            raise refuse(f"resolution = {show(resolution)} does not divide high - low = {show(high - low)} "
                         "into whole steps", parameter=name)
    off = _number(refuse, t, "off", name, required=False)
    off_label = _text(refuse, t, "off_label", name, "off")
    removes_raw = t.get("removes", [])
    if not isinstance(removes_raw, list) or not all(isinstance(r, str) for r in removes_raw):
        raise refuse(f"removes = {removes_raw!r} must be a list of part names", parameter=name)
    if off is not None and off >= low:
        raise refuse(f"off = {show(off)} must lie below the bounds (low = {show(low)}): off is the value outside "
                     "them that switches a part off", parameter=name)
    if off is None and ("off_label" in t or removes_raw):
        raise refuse("off_label and removes need an off value", parameter=name)
    for r in removes_raw:
        if r not in parts:
            raise refuse(f"removes unknown part {r!r}; parts of the robot spec: {', '.join(parts)}", parameter=name)
    drives = _drives(refuse, t["drives"], name, unit, spec_fields)
    p = Parameter(name=name, symbol=symbol, unit=unit, low=low, high=high, nominal=nominal, drives=drives,
                  resolution=resolution, off=off, off_label=off_label, removes=tuple(removes_raw), format=fmt,
                  description=_text(refuse, t, "description", name, ""))
    if not p.allows(nominal):
        where = "is not on its resolution grid" if low <= nominal <= high else "is outside its bounds"
        raise refuse(f"nominal = {show(nominal)} {where}; allowed: {p.range_text()}", parameter=name)
    for d in drives:
        if d.target == "spring.wheel_diameter":
            if not low > 0:
                raise refuse(f"a spring wheel needs a positive diameter: low = {show(low)} must be > 0 "
                             "(use off = 0 for no spring)", parameter=name)
            if off is not None and off != 0.0:
                raise refuse(f"off = {show(off)}: the spring is absent at ø = 0 only (off = 0)", parameter=name)
    return p


def _constraint(refuse: _Refuse, i: int, t: object, names: tuple[str, ...]) -> Constraint:
    if not isinstance(t, dict):
        raise refuse(f"constraints[{i}] must be a table, got {t!r}")
    cname = t.get("name", f"#{i + 1}")
    if not isinstance(cname, str):
        raise refuse(f"constraints[{i}]: name = {cname!r} must be a string")
    unknown = sorted(set(t) - set(_CONSTRAINT_KEYS))
    if unknown:
        raise refuse(f"unknown key(s) {', '.join(unknown)}; keys: {', '.join(_CONSTRAINT_KEYS)}", constraint=cname)
    expr = t.get("expr")
    if not isinstance(expr, dict) or not expr:
        raise refuse("expr must be a table of parameter = coefficient, e.g. {thigh_scale = 1.0, "
                     f"shank_scale = -1.0}}, got {expr!r}", constraint=cname)
    terms = []
    for n, c in expr.items():
        if n not in names:
            raise refuse(f"unknown parameter {n!r}; parameters: {', '.join(names)}", constraint=cname)
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(float(c)) or c == 0:
            raise refuse(f"{n} = {c!r}: a coefficient is a finite non-zero number", constraint=cname)
        terms.append((n, float(c)))
    terms.sort(key=lambda nc: names.index(nc[0]))
    lo = _number(refuse, t, "min", None, required=False, constraint=cname)
    hi = _number(refuse, t, "max", None, required=False, constraint=cname)
    if lo is None and hi is None:
        raise refuse("needs max (Σ ≤ max), min (Σ ≥ min) or both", constraint=cname)
    if lo is not None and hi is not None and lo > hi:
        raise refuse(f"min = {lo:g} > max = {hi:g}: no value satisfies it", constraint=cname)
    desc = t.get("description", "")
    return Constraint(cname, tuple(terms), lo, hi, desc if isinstance(desc, str) else "")


def _single_feasible(params: tuple[Parameter, ...], names: tuple[str, ...], c: Constraint) -> bool:
    """One constraint, exactly and without scipy: over each choice of off/on for its parameters with an
    off value, Σ coefficient·parameter takes every value of an interval; some interval must meet the
    constraint's [min, max]."""
    terms = [(params[names.index(n)], coef) for n, coef in c.terms]
    switchable = [i for i, (p, _) in enumerate(terms) if p.off is not None]
    for offs in itertools.product((False, True), repeat=len(switchable)):
        off_set = {i for i, on in zip(switchable, offs) if on}
        lo = hi = 0.0
        for i, (p, coef) in enumerate(terms):
            ends = (coef * p.off,) * 2 if i in off_set else (coef * p.low, coef * p.high)
            lo, hi = lo + min(ends), hi + max(ends)
        if (c.max is None or lo <= c.max) and (c.min is None or hi >= c.min):
            return True
    return False


def _lp_feasible(params: tuple[Parameter, ...], names: tuple[str, ...], constraints: Iterable[Constraint]) -> bool:
    """Whether some point of the space (each parameter in [low, high], or at its off value) satisfies all
    `constraints`: exactly for one constraint (`_single_feasible`), else a feasibility LP (scipy's
    HiGHS, the `sim` extra) per choice of off/on for the parameters with an off value they involve."""
    constraints = list(constraints)
    if len(constraints) == 1:
        return _single_feasible(params, names, constraints[0])
    involved = sorted({names.index(n) for c in constraints for n in c.parameters})
    switchable = [i for i in involved if params[i].off is not None]
    rows, rhs = [], []
    for c in constraints:
        a = np.zeros(len(involved))
        for n, coef in c.terms:
            a[involved.index(names.index(n))] = coef
        if c.max is not None:
            rows.append(a)
            rhs.append(c.max)
        if c.min is not None:
            rows.append(-a)
            rhs.append(-c.min)
    from scipy.optimize import linprog

    for offs in itertools.product((False, True), repeat=len(switchable)):
        off_set = {i for i, on in zip(switchable, offs) if on}
        bounds = [(params[i].off, params[i].off) if i in off_set else (params[i].low, params[i].high)
                  for i in involved]
        res = linprog(np.zeros(len(involved)), A_ub=np.array(rows), b_ub=np.array(rhs), bounds=bounds,
                      method="highs")
        if res.status == 0:
            return True
    return False


def _value_range(c: Constraint, space_params: Mapping[str, Parameter]) -> tuple[float, float]:
    lo = hi = 0.0
    for n, coef in c.terms:
        p = space_params[n]
        vals = [coef * p.low, coef * p.high] + ([coef * p.off] if p.off is not None else [])
        lo, hi = lo + min(vals), hi + max(vals)
    return lo, hi


_OBSERVATION_TEXT = {"box": "normalised by the sampling box ((value - box low) / (box high - box low))",
                     "raw": "in raw units"}


def canonical(name: str, parameters: Iterable[Parameter], constraints: Iterable[Constraint],
              designs: Iterable[tuple[str, tuple[float, ...]]], observation: str = "raw") -> str:
    """The canonical JSON text the space's sha256 is taken over. `observation` enters it unless it is
    "raw": before the key existed every policy observed raw values, so spaces recorded then keep their
    sha256 (the thesis's among them)."""
    content = {"format": "dogger-design-space/1", "name": name,
               "parameters": [p.to_dict() for p in parameters],
               "constraints": [c.to_dict() for c in constraints],
               "designs": {n: list(v) for n, v in designs}}
    if observation != "raw":
        content["observation"] = observation
    return json.dumps(content, sort_keys=True, ensure_ascii=False, separators=(",", ":"))


def parse_space(text: str, *, file: str = "<space>") -> DesignSpace:
    """Validate a design-space TOML text; `file` names it in every refusal."""
    from geometry.spec import default_spec, spec_fields

    refuse = _Refuse(file)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise refuse(f"malformed TOML: {exc}") from None
    unknown = sorted(set(raw) - _SPACE_KEYS)
    if unknown:
        raise refuse(f"unknown table(s) {', '.join(unknown)}; allowed: {', '.join(sorted(_SPACE_KEYS))}")
    head = raw.get("space")
    if not isinstance(head, dict) or not isinstance(head.get("name"), str):
        raise refuse('[space] must give name = "<name>"')
    extra = sorted(set(head) - {"name", "description", "observation"})
    if extra:
        raise refuse(f"[space]: unknown key(s) {', '.join(extra)}; keys: name, description, observation")
    observation = head.get("observation", DEFAULT_OBSERVATION)
    if observation not in OBSERVATIONS:
        raise refuse(f"[space] observation = {observation!r}; allowed: {', '.join(repr(o) for o in OBSERVATIONS)} "
                     "(how the policy observes a design: by the sampling box, or in raw units)")
    sname = head["name"]
    if not _NAME.match(sname):
        raise refuse(f"[space] name {sname!r} must be a lower-case identifier (a-z, 0-9, _; a letter first)")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise refuse("[space] description must be a string")
    tables = raw.get("parameters")
    if not isinstance(tables, list) or not tables:
        raise refuse("no [[parameters]]: a design space declares at least one parameter")
    fields = {**spec_fields(), **dict.fromkeys(DESIGN_INPUTS)}
    spec = default_spec()
    parts = tuple(spec.parts_mm)
    params: list[Parameter] = []
    driven: dict[str, str] = {}
    for i, t in enumerate(tables):
        p = _parameter(refuse, i, t, fields, parts)
        if p.name in {q.name for q in params}:
            raise refuse("declared twice: each parameter is one number of the vector", parameter=p.name)
        for d in p.drives:
            if d.target in driven:
                raise refuse(f"drives {d.target}, which parameter {driven[d.target]} already drives: "
                             "one spec field takes one parameter", parameter=p.name)
            driven[d.target] = p.name
        params.append(p)
    params_t = tuple(params)
    names = tuple(p.name for p in params)
    checks = [f"TOML read: {len(params)} parameters [{', '.join(p.symbol for p in params)}]",
              f"every parameter drives a known robot-spec field (robot spec {spec.sha256[:16]}), "
              "each field by one parameter",
              "bounds non-empty and increasing; every nominal inside its bounds"
              + ("; resolution grids divide their ranges" if any(p.resolution for p in params) else "")]
    raw_constraints = raw.get("constraints", [])
    if not isinstance(raw_constraints, list):
        raise refuse("constraints must be an array of tables [[constraints]]")
    constraints = tuple(_constraint(refuse, i, t, names) for i, t in enumerate(raw_constraints))
    if len({c.name for c in constraints}) != len(constraints):
        raise refuse("two constraints share a name")
    by_name = {p.name: p for p in params}
    symbols = {p.name: p.symbol for p in params}
    nominal = {p.name: p.nominal for p in params}
    for c in constraints:
        if not _lp_feasible(params_t, names, [c]):
            lo, hi = _value_range(c, by_name)
            raise refuse(f"no point of the box satisfies {c.text(symbols)} ({', '.join(c.parameters)}): "
                         f"the left side only takes values in [{lo:g}, {hi:g}]", constraint=c.name)
    if len(constraints) > 1 and not _lp_feasible(params_t, names, constraints):
        raise refuse(f"constraints {', '.join(c.name for c in constraints)}: each is satisfiable, but no point "
                     "of the box satisfies all of them")
    for c in constraints:
        if not c.holds(nominal):
            raise refuse(f"the nominal design breaks {c.text(symbols)} (its left side is {c.value(nominal):g})",
                         constraint=c.name)
    if constraints:
        how = "(interval arithmetic)" if len(constraints) == 1 else "(each by interval arithmetic, together by an LP)"
        checks.append(f"{len(constraints)} constraint(s) satisfiable over the box {how} and met by the nominal "
                      "design")
    designs_raw = raw.get("designs", {})
    if not isinstance(designs_raw, dict):
        raise refuse("[designs] must be a table of name = [values]")
    designs = []
    for dname, values in designs_raw.items():
        if not _NAME.match(dname):
            raise refuse(f"design name {dname!r} must be a lower-case identifier")
        if not isinstance(values, list) or len(values) != len(params):
            raise refuse(f"design {dname} must list {len(params)} values [{', '.join(symbols.values())}], "
                         f"got {values!r}")
        try:
            vec = tuple(p.check(v) for p, v in zip(params, values))
        except DesignError as exc:
            raise refuse(f"design {dname}: {exc}", parameter=exc.field) from None
        for c in constraints:
            if not c.holds(dict(zip(names, vec))):
                raise refuse(f"design {dname} breaks {c.text(symbols)}", constraint=c.name)
        designs.append((dname, vec))
    if designs:
        checks.append(f"named designs inside the space: {', '.join(n for n, _ in designs)}")
    checks.append(f"the policy observes a design {_OBSERVATION_TEXT[observation]}")
    digest = hashlib.sha256(canonical(sname, params_t, constraints, designs, observation).encode()).hexdigest()
    return DesignSpace(name=sname, description=description.strip(), file=file, parameters=params_t,
                       observation=observation,
                       constraints=constraints, designs=tuple(designs), sha256=digest, checks=tuple(checks))
