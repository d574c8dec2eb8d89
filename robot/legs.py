"""The record of the legs fitted to this robot: a small TOML file written when legs are assembled
(`dogger robot legs --design D`), so that `robot run` refuses a bundle trained for other legs.

    format = "dogger-legs-1"
    design = [λ1, λ2, λ3, ø mm, o mm]
    fitted = "2026-12-18T10:00:00+00:00"

The file lives at $DOGGER_LEGS_FILE, else $XDG_CONFIG_HOME/dogger/legs.toml (~/.config/dogger/legs.toml).
It is written to a temporary sibling and renamed, so a failed write leaves the old record.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import tomllib
from pathlib import Path
from typing import Mapping, Sequence

LEGS_FORMAT = "dogger-legs-1"
ENV = "DOGGER_LEGS_FILE"
DESIGN_TOLERANCE = 1e-6  # per entry, absolute (λ are ~1, ø and o in mm)


class LegsError(ValueError):
    """The legs record is malformed, or does not match a bundle's design."""


def default_path(environ: Mapping[str, str] = os.environ) -> Path:
    if environ.get(ENV):
        return Path(environ[ENV])
    base = environ.get("XDG_CONFIG_HOME") or str(Path(environ.get("HOME") or Path.home()) / ".config")
    return Path(base) / "dogger" / "legs.toml"


def _check_vector(design: Sequence[float], where: str) -> list[float]:
    if not isinstance(design, (list, tuple)) or len(design) != 5:
        raise LegsError(f"{where}: design must be 5 numbers [λ1, λ2, λ3, ø, o], got {design!r}")
    out = []
    for v in design:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise LegsError(f"{where}: design holds {v!r}, not a finite number")
        out.append(float(v))
    return out


def write_legs(path: Path, design: Sequence[float], note: str = "") -> Path:
    """Write the record atomically; returns the path."""
    vector = _check_vector(list(design), str(path))
    when = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    text = (f'format = "{LEGS_FORMAT}"\n'
            f"design = [{', '.join(repr(v) for v in vector)}]\n"
            f'fitted = "{when}"\n'
            f"note = {_toml_str(note)}\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _toml_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'


def read_legs(path: Path) -> list[float] | None:
    """The fitted design, or None when there is no record; LegsError when it is malformed."""
    if not path.exists():
        return None
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise LegsError(f"{path}: unreadable legs record: {exc}") from None
    if data.get("format") != LEGS_FORMAT:
        raise LegsError(f"{path}: format must be {LEGS_FORMAT!r}, got {data.get('format')!r}")
    unknown = sorted(set(data) - {"format", "design", "fitted", "note"})
    if unknown:
        raise LegsError(f"{path}: unknown key(s) {', '.join(unknown)}")
    return _check_vector(data.get("design"), str(path))


def same_design(a: Sequence[float], b: Sequence[float]) -> bool:
    return len(a) == len(b) and all(abs(x - y) <= DESIGN_TOLERANCE for x, y in zip(a, b))


def check_legs(path: Path, bundle_design: Sequence[float]) -> list[float]:
    """The fitted design, if it equals the bundle's; LegsError naming both otherwise, or when there is
    no record."""
    fitted = read_legs(path)
    if fitted is None:
        raise LegsError(f"no legs record at {path}: record the fitted legs with "
                        f"`dogger robot legs --design D` (or pass --other-legs to run anyway)")
    if not same_design(fitted, bundle_design):
        raise LegsError(f"the bundle is for design {list(bundle_design)} but the legs fitted are "
                        f"{fitted} ({path}); pass --other-legs to run it on them anyway")
    return fitted
