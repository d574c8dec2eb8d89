"""The study folder's record: `stages.json`, file digests, atomic stage folders, the folder lock.

`stages.json`::

    {"format": "dogger-study/1",
     "study": {"name": ..., "digest": sha256 of the spec's identity, "identity": {...}},
     "package_version": "0.1.0", "robot_spec_sha256": "...", "created": "...",
     "stages": {"policy": {"inputs": sha256, "digest": sha256, "files": {relpath: sha256},
                           "finished": "...", "seconds": 12.3, "info": {...}}, ...}}

A stage's `inputs` hash covers the study spec's digest, the package version, the robot spec's sha256
and the `digest` of every stage it reads; its `digest` covers its deterministic output files. A
finished stage is skipped when its inputs hash is unchanged and every recorded file is still there
with the same sha256; otherwise it runs again, and so does every later stage whose inputs change.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from codesign.study.spec import StudyError, StudySpec

FORMAT = "dogger-study/1"
STAGES_FILE = "stages.json"
SPEC_FILE = "study.toml"
PARTIAL = ".partial"


def package_version() -> str:
    try:
        return metadata.version("dogger-codesign")
    except metadata.PackageNotFoundError:  # pragma: no cover - source tree without install
        return "unknown"


def robot_spec_sha256() -> str:
    from geometry.spec import default_spec

    return default_spec().sha256


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_SIDECARS = ("-wal", "-shm", "-journal")  # SQLite's own files beside a database: come and go


def file_hashes(root: Path) -> dict[str, str]:
    """relpath (posix) -> sha256 of every file under `root` (SQLite sidecar files left out), sorted."""
    root = Path(root)
    return {p.relative_to(root).as_posix(): sha256_file(p)
            for p in sorted(root.rglob("*")) if p.is_file() and not p.name.endswith(_SIDECARS)}


def digest_of(files: dict[str, str], keep: Callable[[str], bool] = lambda rel: True) -> str:
    """One sha256 over the (relpath, sha256) pairs that `keep` accepts."""
    items = sorted((k, v) for k, v in files.items() if keep(k))
    return hashlib.sha256(json.dumps(items).encode()).hexdigest()


def json_hash(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)


class StudyFolder:
    """The study folder DIR and its `stages.json`."""

    def __init__(self, root: Path, spec: StudySpec) -> None:
        self.root = Path(root)
        self.spec = spec
        self.record: dict[str, Any] = {}

    # ----- identity -------------------------------------------------------------------------
    def header(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "study": {"name": self.spec.name, "digest": self.spec.digest(), "identity": self.spec.identity()},
            "package_version": package_version(),
            "robot_spec_sha256": robot_spec_sha256(),
        }

    @staticmethod
    def read_record(root: Path) -> dict[str, Any] | None:
        path = Path(root) / STAGES_FILE
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise StudyError(
                f"{path}: unreadable ({exc}); it is not a study folder this version can resume") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise StudyError(f"{path}: format {data.get('format') if isinstance(data, dict) else None!r}, "
                             f"this version reads {FORMAT!r}")
        return data

    def check(self) -> bool:
        """Refuse a folder of another study, package version or robot spec; True if it is new."""
        record = self.read_record(self.root)
        if record is None:
            if self.root.exists() and (not self.root.is_dir()
                                       or any(p.name != ".lock" for p in self.root.iterdir())):
                raise StudyError(f"{self.root} exists and is not a study folder (no {STAGES_FILE}); "
                                 "choose another --out")
            return True
        mine = self.header()
        if record.get("package_version") != mine["package_version"]:
            raise StudyError(
                f"{self.root} was made by dogger-codesign {record.get('package_version')}, this is "
                f"{mine['package_version']}; its results cannot be continued: start a new study folder")
        if record.get("robot_spec_sha256") != mine["robot_spec_sha256"]:
            raise StudyError(
                f"{self.root} was made for robot spec {str(record.get('robot_spec_sha256'))[:12]}…, the "
                f"package's robot spec is now {mine['robot_spec_sha256'][:12]}…: start a new study folder")
        theirs = record.get("study", {})
        if theirs.get("digest") != mine["study"]["digest"]:
            old, new = theirs.get("identity", {}), mine["study"]["identity"]
            diff = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
            detail = "; ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} here" for k in diff[:4])
            raise StudyError(f"{self.root} holds another study ({detail or 'spec digest differs'}); "
                             f"resume it with `dogger study resume {self.root}` or choose another --out")
        self.record = record
        return False

    def create(self, spec_toml: str, task_files: dict[str, str]) -> None:
        """Start a new folder: the spec copy, copies of file tasks, an empty record."""
        self.root.mkdir(parents=True, exist_ok=True)
        if task_files:
            (self.root / "tasks").mkdir(exist_ok=True)
            for name, text in task_files.items():
                (self.root / "tasks" / f"{name}.toml").write_text(text)
        tmp = self.root / f".{SPEC_FILE}.tmp"
        tmp.write_text(spec_toml)
        os.replace(tmp, self.root / SPEC_FILE)
        self.record = {**self.header(), "created": now(), "stages": {}}
        self.save()

    def save(self) -> None:
        write_json(self.root / STAGES_FILE, self.record)

    # ----- stages ---------------------------------------------------------------------------
    def inputs_hash(self, stage: str, upstream: list[str]) -> str:
        stages = self.record.get("stages", {})
        return json_hash({
            "stage": stage, "study": self.spec.digest(), "package_version": package_version(),
            "robot_spec_sha256": robot_spec_sha256(),
            "upstream": {u: stages.get(u, {}).get("digest") for u in upstream},
        })

    def entry(self, stage: str) -> dict[str, Any] | None:
        return self.record.get("stages", {}).get(stage)

    def is_valid(self, stage: str, inputs: str, stable: Callable[[str], bool] = lambda rel: True
                 ) -> tuple[bool, str]:
        """(skip?, why not) for a recorded stage: same inputs, every file there; the `stable` files
        (those in the digest) also unchanged. Others (an Optuna storage that a dashboard opened, a
        STEP file's timestamp) only have to exist."""
        e = self.entry(stage)
        if e is None:
            return False, "not run yet"
        if e.get("inputs") != inputs:
            return False, "its inputs changed"
        out = self.root / stage
        if not out.is_dir():
            return False, f"{out} is missing"
        for rel, sha in e.get("files", {}).items():
            p = out / rel
            if not p.is_file():
                return False, f"{p} is missing"
            if stable(rel) and sha256_file(p) != sha:
                return False, f"{p} changed"
        return True, ""

    def forget(self, stage: str) -> None:
        self.record.setdefault("stages", {}).pop(stage, None)
        self.save()

    def partial(self, stage: str) -> Path:
        return self.root / PARTIAL / stage

    def fresh_partial(self, stage: str, inputs: str, *, keep_matching: bool = False) -> Path:
        """The stage's work folder; kept from an interrupted run only when `keep_matching` and it
        was started with the same inputs (the select stage keeps its Optuna storages)."""
        work = self.partial(stage)
        marker = work / ".inputs"
        if work.exists() and not (keep_matching and marker.is_file() and marker.read_text() == inputs):
            shutil.rmtree(work)
        work.mkdir(parents=True, exist_ok=True)
        marker.write_text(inputs)
        return work

    def commit(self, stage: str, inputs: str, work: Path, *, keep: Callable[[str], bool],
               seconds: float, info: dict[str, Any] | None = None) -> dict[str, Any]:
        """Rename the finished work folder to DIR/<stage> and record it."""
        (work / ".inputs").unlink(missing_ok=True)
        out = self.root / stage
        if out.exists():
            old = self.root / PARTIAL / f"{stage}.old"
            shutil.rmtree(old, ignore_errors=True)
            os.rename(out, old)
            os.rename(work, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(work, out)
        files = file_hashes(out)
        entry = {"inputs": inputs, "digest": digest_of(files, keep), "files": files, "finished": now(),
                 "seconds": round(seconds, 2), "info": info or {}}
        self.record.setdefault("stages", {})[stage] = entry
        self.save()
        return entry

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """One `dogger study` process per folder at a time."""
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / ".lock", "w") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise StudyError(f"{self.root} is in use by another `dogger study` process") from None
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)
