"""The design vector d = [λ1, λ2, λ3, ø, o] (thesis Sec. III-A, Tab. I), as values over a design space.

`Design` is the single source of truth for a leg design: every stage downstream takes one (or an
array of them built with `Design.as_vector`). It is frozen and validated on construction, so an
instance that exists is inside its design space (`geometry.space`; by default the thesis's,
geometry/spaces/thesis.toml, from which FIELDS, SYMBOLS, the ranges, BOX_LOW/BOX_HIGH and NAMED
below are derived).
"""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from geometry.errors import DesignError, DesignSpaceError
from geometry.space import CORE, CORE_DEFAULTS, CORE_FIELDS, DesignSpace, default_space, load_space

# The default design space, geometry/spaces/thesis.toml: every constant below is derived from it.
THESIS: DesignSpace = default_space()
# Field order is the thesis's vector order; it is also the order of the policy's design observation.
FIELDS: tuple[str, ...] = THESIS.names
SYMBOLS: dict[str, str] = THESIS.symbols
SCALE_RANGE = (THESIS["thigh_scale"].low, THESIS["thigh_scale"].high)  # λ1, λ2 and λ3 share it
WHEEL_RANGE_MM = (THESIS["wheel_diameter_mm"].low, THESIS["wheel_diameter_mm"].high)  # or exactly 0: no spring
OFFSET_RANGE_MM = (THESIS["spring_offset_mm"].low, THESIS["spring_offset_mm"].high)
# A number in design text: plain ASCII decimal, optional sign and exponent ("0.75", "-1", "5e0"); nan
# and inf pass on to the range check, which names them. Not float()'s "0.7_5" or non-ASCII digits.
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?i:nan|inf|infinity)",
                      re.ASCII)

# The box the optimiser and the trainer draw from. ø is drawn from [0, 50] and snapped (see
# `Design.from_box`), because the physical part does not exist between 0 and 5 mm.
BOX_LOW = THESIS.box_low
BOX_HIGH = THESIS.box_high

NAMED: dict[str, tuple[float, ...]] = THESIS.named  # Tab. XII


def _pairs(extra: object) -> dict[str, object]:
    try:
        pairs = dict(extra)  # type: ignore[call-overload]
    except (TypeError, ValueError):
        raise DesignError(f"extra must be (name, value) pairs, got {extra!r}") from None
    return pairs


@dataclasses.dataclass(frozen=True)
class Design:
    """One leg design, shared by all four legs: values over a design space (`geometry.space`).

    The five attributes are the quantities every stage's physics takes (the thesis's d); a space
    that does not drive one of them leaves it at the nominal robot's value (scale 1, no spring).
    Values of parameters that drive other spec fields (a second space's hip spacing, say) are in
    `extra`; `robot_spec()` is the spec they give.

    Attributes:
      thigh_scale: λ1, thigh length over its nominal length.
      shank_scale: λ2, shank length over its nominal length.
      foot_scale: λ3, foot length over its nominal length.
      wheel_diameter_mm: ø, spring wheel diameter; 0 means no spring fitted.
      spring_offset_mm: o, wire clamp offset (engagement / preload).
      extra: (name, value) of the space's other parameters, in the space's order.
      space: the design space (default: the thesis's, geometry/spaces/thesis.toml).
    """

    thigh_scale: float
    shank_scale: float
    foot_scale: float
    wheel_diameter_mm: float
    spring_offset_mm: float
    # Not in the hash (the five numbers' hash, as before spaces existed), but compared: designs of two
    # spaces are never equal. Class attributes too, so designs pickled before spaces existed load.
    extra: tuple[tuple[str, float], ...] = dataclasses.field(default=(), kw_only=True, repr=False, hash=False)
    space: DesignSpace = dataclasses.field(default=THESIS, kw_only=True, repr=False, hash=False)

    def __post_init__(self) -> None:
        space = self.space
        if not isinstance(space, DesignSpace):
            raise DesignError(f"space must be a DesignSpace, got {space!r}")
        extra = _pairs(self.extra)
        own = [p.name for p in space.parameters if p.core_field is None]
        unknown = sorted(set(extra) - set(own))
        if unknown:
            raise DesignError(f"design space {space.name} has no parameter(s) {', '.join(unknown)} besides the "
                              f"five thesis quantities; its parameters: {', '.join(space.names)}")
        values: dict[str, float] = {}
        for p in space.parameters:
            if p.core_field is not None:
                raw = getattr(self, p.core_field)
            elif p.name in extra:
                raw = extra[p.name]
            else:
                raise DesignError(f"{p.name} ({p.symbol}) is missing; allowed: {p.range_text()}", field=p.name)
            values[p.name] = p.check(raw)
        driven = {p.core_field: p.name for p in space.parameters if p.core_field is not None}
        for field in CORE_FIELDS:
            if field in driven:
                object.__setattr__(self, field, values[driven[field]])
                continue
            raw = getattr(self, field)
            fixed = CORE_DEFAULTS[field]
            if isinstance(raw, bool) or not isinstance(raw, (int, float, np.floating, np.integer)) \
                    or float(raw) != fixed:
                raise DesignError(f"{field} = {raw!r} is fixed at {fixed:g} in design space {space.name} "
                                  "(no parameter of it drives this)", field=field)
            object.__setattr__(self, field, float(raw))
        object.__setattr__(self, "extra", tuple((n, values[n]) for n in own))
        for c in space.constraints:
            if not c.holds(values):
                raise DesignError(f"the design breaks constraint {c.name} of design space {space.name}: "
                                  f"{c.text(space.symbols)} (its left side is {c.value(values):g})",
                                  field=c.parameters[0])

    def __repr__(self) -> str:
        core = ", ".join(f"{f}={getattr(self, f)!r}" for f in CORE_FIELDS)
        if self.space == THESIS:
            return f"Design({core})"
        return f"Design({core}, extra={self.extra!r}, space={self.space.name!r})"

    # ----- views -----------------------------------------------------------------------------
    @property
    def has_spring(self) -> bool:
        return self.wheel_diameter_mm > 0.0

    @property
    def wheel_radius_m(self) -> float:
        return self.wheel_diameter_mm / 2000.0

    @property
    def spring_offset_m(self) -> float:
        return self.spring_offset_mm / 1000.0

    @property
    def values(self) -> dict[str, float]:
        """The space's parameters -> value, in the space's order."""
        extra = dict(self.extra)
        return {p.name: (getattr(self, p.core_field) if p.core_field is not None else extra[p.name])
                for p in self.space.parameters}

    def as_vector(self) -> np.ndarray:
        """[λ1, λ2, λ3, ø (mm), o (mm)] as float64, the thesis's order and units: what the batched model
        fields take (for the thesis's space this is also `space_vector()`)."""
        return np.array([getattr(self, f) for f in CORE_FIELDS], dtype=np.float64)

    def space_vector(self) -> np.ndarray:
        """The values over the design space, in its order (float64)."""
        return np.array(list(self.values.values()), dtype=np.float64)

    def as_dict(self) -> dict[str, float]:
        """The space's parameters -> value (the thesis's: the five fields)."""
        return self.values

    def spec_overrides(self) -> dict[str, float]:
        """`section.key` -> value the design sets in the robot spec, beyond the five thesis quantities
        (which every stage takes from the design itself). A parameter at its off value sets nothing."""
        from geometry.spec import spec_fields

        out: dict[str, float] = {}
        values = self.values
        for p in self.space.parameters:
            x = values[p.name]
            if p.off is not None and x == p.off:
                continue
            for d in p.drives:
                if d.target in CORE_TARGETS:
                    continue
                out[d.target] = x * spec_fields()[d.target] if d.kind == "scale" else x
        return out

    def robot_spec(self):
        """The robot spec this design builds on: the packaged spec with `spec_overrides()` set (the
        packaged spec itself, the same object, when there are none)."""
        from geometry.spec import spec_with

        return spec_with(self.spec_overrides())

    def absent_parts(self) -> frozenset[str]:
        """Parts switched off by a parameter at its off value (ø = 0: spring_wheel, wire_clamp)."""
        values = self.values
        return frozenset(r for p in self.space.parameters if p.off is not None and values[p.name] == p.off
                         for r in p.removes)

    def label(self) -> str:
        v = self.space_vector()
        for name, values in self.space.designs:
            if np.allclose(v, values):
                return name
        return "d[" + ",".join(f"{x:g}" for x in v) + "]"

    def to_toml(self) -> str:
        lines = ["[design]"] + [f"{n} = {x!r}" for n, x in self.values.items()]
        if self.space != THESIS:
            lines += ["", "[space]"] + [f"{k} = {json.dumps(v, ensure_ascii=False)}"
                                        for k, v in self.space.record().items()]
        return "\n".join(lines) + "\n"

    # ----- constructors ----------------------------------------------------------------------
    @classmethod
    def from_values(cls, values: Mapping[str, object], space: DesignSpace | str | None = None) -> "Design":
        """A design from every parameter of `space` by name (unvalidated values; validated here)."""
        space = load_space(space)
        unknown = sorted(set(values) - set(space.names))
        if unknown:
            raise DesignError(f"unknown parameter(s) {', '.join(unknown)}; parameters of design space "
                              f"{space.name}: {', '.join(space.names)}", field=unknown[0])
        core = dict(CORE_DEFAULTS)
        extra = []
        for p in space.parameters:
            if p.name not in values:
                raise DesignError(f"{p.name} ({p.symbol}) is missing; allowed: {p.range_text()}", field=p.name)
            if p.core_field is not None:
                core[p.core_field] = values[p.name]  # type: ignore[assignment]
            else:
                extra.append((p.name, values[p.name]))
        return cls(*(core[f] for f in CORE_FIELDS), extra=tuple(extra), space=space)  # type: ignore[arg-type]

    @classmethod
    def from_vector(cls, values: Iterable[object], space: DesignSpace | str | None = None) -> "Design":
        space = load_space(space)
        values = list(values)
        if len(values) != space.dimension:
            raise DesignError(
                f"a design has {space.dimension} values ({space.vector_text()}), got {len(values)}: {values!r}"
            )
        if space == THESIS:
            return cls(*values)  # type: ignore[arg-type]
        return cls.from_values(dict(zip(space.names, values)), space)

    @classmethod
    def nominal(cls, space: DesignSpace | str | None = None) -> "Design":
        space = load_space(space)
        return cls.from_vector(space.nominal, space)

    @classmethod
    def named(cls, name: str, space: DesignSpace | str | None = None) -> "Design":
        space = load_space(space)
        key = name.strip().lower().replace("*", "star")
        if key not in space.named:
            known = ", ".join(space.named) or f"none in design space {space.name}"
            raise DesignError(f"unknown design name {name!r}; known names: {known}")
        return cls.from_vector(space.named[key], space)

    @classmethod
    def parse(cls, text: str, space: DesignSpace | str | None = None) -> "Design":
        """A named design, `"λ1,λ2,λ3,ø,o"` (the space's values in its order), `name=value` pairs
        (`"thigh_scale=0.9,wheel_diameter_mm=20"`: the others at their nominal; a first pair
        `space=NAME_OR_FILE` picks the space), or the path of a TOML file with a [design] table.
        `space` is the space of names, vectors and pairs; a file or `space=` pair that names another
        gives a design of that one (a stage that needs one space compares `design.space`)."""
        text = text.strip()
        space = load_space(space)
        names = ", ".join(space.named)
        if not text:
            raise DesignError(f"empty design; give a name ({names}) or {space.dimension} numbers")
        if text.lower().replace("*", "star") in space.named:
            return cls.named(text, space)
        if text.endswith(".toml"):
            return cls.from_toml_file(Path(text))
        if "=" in text:
            return cls._from_pairs(text, space)
        parts = [p.strip() for p in text.split(",")]
        if len(parts) == 1:
            raise DesignError(
                f"unknown design {text!r}; give a name ({names}), "
                f"{space.dimension} comma-separated numbers {space.vector_text()}, "
                f"name=value pairs ({space.names[0]}=...), or a .toml file"
            )
        if len(parts) != space.dimension:
            raise DesignError(f"a design has {space.dimension} values {space.vector_text()}; "
                              f"got {len(parts)} in {text!r}")
        values = [_number(space[n], part) for n, part in zip(space.names, parts)]
        return cls.from_vector(values, space)

    @classmethod
    def _from_pairs(cls, text: str, space: DesignSpace) -> "Design":
        pairs = [p.strip() for p in text.split(",")]
        if pairs and pairs[0].replace(" ", "").startswith("space="):
            space, pairs = load_space(pairs[0].split("=", 1)[1].strip()), pairs[1:]
        given: dict[str, float] = {}
        for pair in pairs:
            key, sep, value = (x.strip() for x in pair.partition("="))
            if not sep or not key:
                raise DesignError(f"{pair!r} in {text!r} is not name=value; parameters of design space "
                                  f"{space.name}: {', '.join(space.names)}")
            if key not in space.names:
                raise DesignError(f"unknown parameter {key!r} in {text!r}; parameters of design space "
                                  f"{space.name}: {', '.join(space.names)}", field=key)
            if key in given:
                raise DesignError(f"{key} is given twice in {text!r}", field=key)
            given[key] = _number(space[key], value)
        values = {p.name: given.get(p.name, p.nominal) for p in space.parameters}
        return cls.from_values(values, space)

    @classmethod
    def from_toml(cls, text: str, *, source: str = "<toml>", base: Path | None = None) -> "Design":
        """A [design] table (keys: the space's parameters; all of them); an optional [space] table
        {name, sha256, file} (or `space = "NAME_OR_FILE"`) names a space other than the thesis's.
        `base`: the folder a relative space file is read from."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise DesignError(f"{source}: malformed TOML: {exc}") from None
        space = _space_of_file(data.get("space"), source, base) if "space" in data else THESIS
        table = data.get("design", {k: v for k, v in data.items() if k != "space"})
        if not isinstance(table, dict):
            raise DesignError(f"{source}: [design] must be a table")
        unknown = sorted(set(table) - set(space.names))
        if unknown:
            raise DesignError(
                f"{source}: unknown key(s) {', '.join(unknown)} in [design]; keys: {', '.join(space.names)}"
            )
        missing = [f for f in space.names if f not in table]
        if missing:
            raise DesignError(f"{source}: missing key(s) {', '.join(missing)} in [design]")
        return cls.from_vector([table[f] for f in space.names], space)

    @classmethod
    def from_toml_file(cls, path: Path) -> "Design":
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise DesignError(f"cannot read design file {path}: {exc.strerror}") from None
        return cls.from_toml(text, source=str(path), base=Path(path).parent)

    @classmethod
    def from_box(cls, values: Iterable[float], space: DesignSpace | str | None = None) -> "Design":
        """A design from a point of the sampling box [box_low, box_high] of the space.

        ø values between 0 and 5 mm cannot be printed: below 2.5 mm they mean "no spring" (0),
        from 2.5 to 5 mm the smallest wheel (5 mm); in general a value between a parameter's off
        value and its bounds snaps to the nearer one, and a value with a resolution to its grid.
        Everything else must already be in range.
        """
        space = load_space(space)
        v = np.asarray(list(values), dtype=np.float64)
        if v.shape != (space.dimension,):
            raise DesignError(f"a design has {space.dimension} values, got shape {v.shape}")
        return cls.from_vector(space.snap(v).tolist(), space)


CORE_TARGETS = frozenset(c[1] for c in CORE)  # the spec fields of the five thesis quantities


def _number(p, text: str) -> float:
    """A design-text number for parameter `p` (ASCII decimal; see _DECIMAL), or its refusal."""
    try:
        if not _DECIMAL.fullmatch(text):  # float() also reads '0.7_5', 'inf', non-ASCII digits
            raise ValueError(text)
        return float(text)
    except ValueError:
        raise DesignError(f"{p.name} ({p.symbol}) = {text!r} is not a number; allowed: {p.range_text()}",
                          field=p.name) from None


def _space_of_file(entry: object, source: str, base: Path | None) -> DesignSpace:
    """The space a design file names: a string (shipped name or file) or {name, sha256, file}."""
    if isinstance(entry, str):
        return load_space(_relative(entry, base))
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
        raise DesignError(f'{source}: [space] must give name (and sha256, file), or space = "NAME_OR_FILE"')
    file, sha = entry.get("file"), entry.get("sha256")
    if isinstance(file, str) and file and not file.startswith("geometry/spaces/"):
        space = load_space(_relative(file, base))
    else:
        space = load_space(entry["name"])
    if space.name != entry["name"] or (sha is not None and sha != space.sha256):
        raise DesignSpaceError(f"{source}: [space] names {entry['name']} (sha256 {str(sha)[:12]}), but "
                               f"{space.file} holds {space.name} (sha256 {space.sha256[:12]}): the space "
                               "file changed since this design was written")
    return space


def _relative(file: str, base: Path | None) -> str:
    path = Path(file)
    if base is not None and not path.is_absolute() and (file.endswith(".toml") or "/" in file) \
            and not path.exists() and (base / path).exists():
        return str(base / path)
    return file


def snap_wheel_diameter(wheel_mm):
    """Map ø drawn from [0, 50] onto the printable set {0} ∪ [5, 50] (works on arrays too)."""
    return THESIS["wheel_diameter_mm"].snap(wheel_mm)


def parse_designs(text: str, space: DesignSpace | str | None = None) -> list[Design]:
    """A `;`-separated or name list: "d1n,d2n,d1star" or "1,1,1,0,0;0.9,1,1,20,3"."""
    space = load_space(space)
    text = text.strip()
    if ";" in text:
        return [Design.parse(t, space) for t in text.split(";") if t.strip()]
    tokens = [t.strip() for t in text.split(",") if t.strip()]
    if tokens and all(t.lower().replace("*", "star") in space.named for t in tokens):
        return [Design.named(t, space) for t in tokens]
    return [Design.parse(text, space)]
