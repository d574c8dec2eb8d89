"""The design vector d = [λ1, λ2, λ3, ø, o] (thesis Sec. III-A, Tab. I).

`Design` is the single source of truth for a leg design: every stage downstream takes one (or an
array of them built with `Design.as_vector`). It is frozen and validated on construction, so an
instance that exists is inside the design box.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path
from typing import Iterable

import numpy as np

from geometry.errors import DesignError

# Field order is the thesis's vector order; it is also the order of the policy's design observation.
FIELDS: tuple[str, ...] = (
    "thigh_scale",
    "shank_scale",
    "foot_scale",
    "wheel_diameter_mm",
    "spring_offset_mm",
)
SYMBOLS: dict[str, str] = {
    "thigh_scale": "λ1",
    "shank_scale": "λ2",
    "foot_scale": "λ3",
    "wheel_diameter_mm": "ø",
    "spring_offset_mm": "o",
}
SCALE_RANGE = (0.70, 1.30)
WHEEL_RANGE_MM = (5.0, 50.0)  # or exactly 0: no spring fitted
OFFSET_RANGE_MM = (0.0, 10.0)
# A number in design text: plain ASCII decimal, optional sign and exponent ("0.75", "-1", "5e0"); nan
# and inf pass on to the range check, which names them. Not float()'s "0.7_5" or non-ASCII digits.
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?i:nan|inf|infinity)",
                      re.ASCII)

# The box the optimiser and the trainer draw from. ø is drawn from [0, 50] and snapped (see
# `Design.from_box`), because the physical part does not exist between 0 and 5 mm.
BOX_LOW = np.array([SCALE_RANGE[0]] * 3 + [0.0, OFFSET_RANGE_MM[0]])
BOX_HIGH = np.array([SCALE_RANGE[1]] * 3 + [WHEEL_RANGE_MM[1], OFFSET_RANGE_MM[1]])

NAMED: dict[str, tuple[float, float, float, float, float]] = {
    # Tab. XII
    "d1n": (1.00, 1.00, 1.00, 0.0, 0.0),
    "d2n": (1.00, 1.00, 1.00, 25.0, 5.0),
    "d1star": (0.86, 1.02, 1.28, 33.0, 6.0),
    "d2star": (1.30, 0.70, 1.30, 38.0, 2.0),
}


def _range_text(field: str) -> str:
    if field == "wheel_diameter_mm":
        return "0 (no spring) or 5 to 50 mm"
    if field == "spring_offset_mm":
        return "0 to 10 mm"
    return "0.70 to 1.30"


def _check_value(field: str, value: object) -> float:
    symbol = SYMBOLS[field]
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise DesignError(
            f"{field} ({symbol}) must be a number, got {value!r}; allowed: {_range_text(field)}",
            field=field,
        )
    x = float(value)
    if not math.isfinite(x):
        raise DesignError(
            f"{field} ({symbol}) = {x} is not finite; allowed: {_range_text(field)}", field=field
        )
    if field == "wheel_diameter_mm":
        ok = x == 0.0 or WHEEL_RANGE_MM[0] <= x <= WHEEL_RANGE_MM[1]
    elif field == "spring_offset_mm":
        ok = OFFSET_RANGE_MM[0] <= x <= OFFSET_RANGE_MM[1]
    else:
        ok = SCALE_RANGE[0] <= x <= SCALE_RANGE[1]
    if not ok:
        raise DesignError(
            f"{field} ({symbol}) = {x:g} is out of range; allowed: {_range_text(field)}",
            field=field,
        )
    return x


@dataclasses.dataclass(frozen=True)
class Design:
    """One leg design, shared by all four legs.

    Attributes:
      thigh_scale: λ1, thigh length over its nominal length.
      shank_scale: λ2, shank length over its nominal length.
      foot_scale: λ3, foot length over its nominal length.
      wheel_diameter_mm: ø, spring wheel diameter; 0 means no spring fitted.
      spring_offset_mm: o, wire clamp offset (engagement / preload).
    """

    thigh_scale: float
    shank_scale: float
    foot_scale: float
    wheel_diameter_mm: float
    spring_offset_mm: float

    def __post_init__(self) -> None:
        for field in FIELDS:
            object.__setattr__(self, field, _check_value(field, getattr(self, field)))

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

    def as_vector(self) -> np.ndarray:
        """[λ1, λ2, λ3, ø (mm), o (mm)] as float64, the thesis's order and units."""
        return np.array([getattr(self, f) for f in FIELDS], dtype=np.float64)

    def as_dict(self) -> dict[str, float]:
        return {f: getattr(self, f) for f in FIELDS}

    def label(self) -> str:
        for name, values in NAMED.items():
            if np.allclose(self.as_vector(), values):
                return name
        return "d[" + ",".join(f"{v:g}" for v in self.as_vector()) + "]"

    def to_toml(self) -> str:
        lines = ["[design]"] + [f"{f} = {getattr(self, f)!r}" for f in FIELDS]
        return "\n".join(lines) + "\n"

    # ----- constructors ----------------------------------------------------------------------
    @classmethod
    def from_vector(cls, values: Iterable[object]) -> "Design":
        values = list(values)
        if len(values) != len(FIELDS):
            raise DesignError(
                f"a design has {len(FIELDS)} values (λ1,λ2,λ3,ø,o), got {len(values)}: {values!r}"
            )
        return cls(*values)  # type: ignore[arg-type]

    @classmethod
    def named(cls, name: str) -> "Design":
        key = name.strip().lower().replace("*", "star")
        if key not in NAMED:
            raise DesignError(f"unknown design name {name!r}; known names: {', '.join(NAMED)}")
        return cls(*NAMED[key])

    @classmethod
    def parse(cls, text: str) -> "Design":
        """A named design, `"λ1,λ2,λ3,ø,o"`, or the path of a TOML file with a [design] table."""
        text = text.strip()
        if not text:
            raise DesignError("empty design; give a name (d1n, d2n, d1star, d2star) or 5 numbers")
        if text.lower().replace("*", "star") in NAMED:
            return cls.named(text)
        if text.endswith(".toml"):
            return cls.from_toml_file(Path(text))
        parts = [p.strip() for p in text.split(",")]
        if len(parts) == 1:
            raise DesignError(
                f"unknown design {text!r}; give a name ({', '.join(NAMED)}), "
                "5 comma-separated numbers λ1,λ2,λ3,ø,o, or a .toml file"
            )
        if len(parts) != len(FIELDS):
            raise DesignError(f"a design has 5 values λ1,λ2,λ3,ø,o; got {len(parts)} in {text!r}")
        values: list[object] = []
        for field, part in zip(FIELDS, parts):
            try:
                if not _DECIMAL.fullmatch(part):  # float() also reads '0.7_5', 'inf', non-ASCII digits
                    raise ValueError(part)
                values.append(float(part))
            except ValueError:
                raise DesignError(
                    f"{field} ({SYMBOLS[field]}) = {part!r} is not a number; "
                    f"allowed: {_range_text(field)}",
                    field=field,
                ) from None
        return cls.from_vector(values)

    @classmethod
    def from_toml(cls, text: str, *, source: str = "<toml>") -> "Design":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise DesignError(f"{source}: malformed TOML: {exc}") from None
        table = data.get("design", data)
        if not isinstance(table, dict):
            raise DesignError(f"{source}: [design] must be a table")
        unknown = sorted(set(table) - set(FIELDS))
        if unknown:
            raise DesignError(
                f"{source}: unknown key(s) {', '.join(unknown)} in [design]; keys: {', '.join(FIELDS)}"
            )
        missing = [f for f in FIELDS if f not in table]
        if missing:
            raise DesignError(f"{source}: missing key(s) {', '.join(missing)} in [design]")
        return cls(*(table[f] for f in FIELDS))

    @classmethod
    def from_toml_file(cls, path: Path) -> "Design":
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise DesignError(f"cannot read design file {path}: {exc.strerror}") from None
        return cls.from_toml(text, source=str(path))

    @classmethod
    def from_box(cls, values: Iterable[float]) -> "Design":
        """A design from a point of the sampling box [BOX_LOW, BOX_HIGH].

        ø values between 0 and 5 mm cannot be printed: below 2.5 mm they mean "no spring" (0),
        from 2.5 to 5 mm the smallest wheel (5 mm). Everything else must already be in range.
        """
        v = np.asarray(list(values), dtype=np.float64)
        if v.shape != (len(FIELDS),):
            raise DesignError(f"a design has 5 values, got shape {v.shape}")
        v[3] = snap_wheel_diameter(v[3])
        return cls.from_vector(v.tolist())


def snap_wheel_diameter(wheel_mm):
    """Map ø drawn from [0, 50] onto the printable set {0} ∪ [5, 50] (works on arrays too)."""
    w = np.asarray(wheel_mm, dtype=np.float64)
    snapped = np.where(w < 2.5, 0.0, np.maximum(w, WHEEL_RANGE_MM[0]))
    return float(snapped) if snapped.ndim == 0 else snapped


def parse_designs(text: str) -> list[Design]:
    """A `;`-separated or name list: "d1n,d2n,d1star" or "1,1,1,0,0;0.9,1,1,20,3"."""
    text = text.strip()
    if ";" in text:
        return [Design.parse(t) for t in text.split(";") if t.strip()]
    tokens = [t.strip() for t in text.split(",") if t.strip()]
    if tokens and all(t.lower().replace("*", "star") in NAMED for t in tokens):
        return [Design.named(t) for t in tokens]
    return [Design.parse(text)]
