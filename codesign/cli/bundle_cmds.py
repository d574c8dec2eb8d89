"""`dogger deploy BUNDLE --to PATH|HOST:PATH`: copy a verified bundle to the robot, atomically.

Local: copy to a temporary sibling of PATH, then rename it into place (an existing PATH is moved
aside and removed only after the rename). Remote: rsync (or scp -r when rsync is absent) to
``PATH.tmp-<id>`` on the host, then one ssh command renames it into place. The bundle is verified
before anything is copied. (`dogger bundle` is wired by the trainer's command group.)
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import uuid
from pathlib import Path

import typer

from codesign.cli._common import console, fail, refusals

_REMOTE = re.compile(r"^(?P<host>[A-Za-z0-9_.@\-\[\]:]+?):(?P<path>.+)$")


def split_target(target: str) -> tuple[str | None, str]:
    """'host:/opt/dogger' -> ('host', '/opt/dogger'); a local path -> (None, path)."""
    if target.startswith(("/", ".", "~")) or re.match(r"^[A-Za-z]:[\\/]", target):
        return None, target
    m = _REMOTE.match(target)
    if m and "/" not in m.group("host"):
        return m.group("host"), m.group("path")
    return None, target


def deploy_local(bundle: Path, dest: Path, force: bool) -> Path:
    """Copy `bundle` to `dest` via a temporary sibling and a rename."""
    from printable.staging import staged_dir

    if dest.exists() and not force:
        fail(f"{dest} exists; pass --force to replace it")
    with staged_dir(dest) as tmp:
        shutil.copytree(bundle, tmp, dirs_exist_ok=True)
    return dest


def remote_commands(bundle: Path, host: str, path: str) -> list[list[str]]:
    """The subprocess argv lists that copy `bundle` to host:path atomically."""
    tmp = f"{path.rstrip('/')}.tmp-{uuid.uuid4().hex[:8]}"
    old = f"{path.rstrip('/')}.old-{uuid.uuid4().hex[:8]}"
    if shutil.which("rsync"):
        copy = ["rsync", "-a", "--delete", f"{bundle}/", f"{host}:{tmp}/"]
    else:
        copy = ["scp", "-r", "-q", str(bundle), f"{host}:{tmp}"]
    q = shlex.quote
    swap = (f"mkdir -p $(dirname {q(path)}) && if [ -e {q(path)} ]; then mv {q(path)} {q(old)}; fi && "
            f"mv {q(tmp)} {q(path)} && rm -rf {q(old)}")
    return [["ssh", host, f"mkdir -p $(dirname {q(tmp)})"], copy, ["ssh", host, swap]]


def deploy(
    bundle: Path = typer.Argument(..., help="bundle directory (verified before copying)"),
    to: str = typer.Option(..., "--to", help="PATH or HOST:PATH, e.g. jetson:/opt/dogger/bundle"),
    force: bool = typer.Option(False, help="replace an existing local PATH"),
) -> None:
    """Copy a verified policy bundle to the robot (atomic rename at the destination)."""
    from robot.bundle import load_bundle

    with refusals():
        load_bundle(bundle)
        host, path = split_target(to)
        if host is None:
            dest = deploy_local(bundle, Path(path).expanduser(), force)
            console.print(f"[green]deployed[/] {bundle} -> {dest}")
            return
        for argv in remote_commands(bundle, host, path):
            try:
                result = subprocess.run(argv, capture_output=True, text=True, timeout=300)
            except FileNotFoundError:
                fail(f"{argv[0]} not found; install openssh/rsync or copy the bundle by hand")
            if result.returncode != 0:
                fail(f"{' '.join(argv[:2])} failed ({result.returncode}): {result.stderr.strip()[:300]}", 1)
        console.print(f"[green]deployed[/] {bundle} -> {host}:{path}")


def register(app: typer.Typer) -> None:
    app.command("deploy")(deploy)
