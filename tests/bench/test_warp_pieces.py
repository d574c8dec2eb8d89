"""warp-lang travels to the GPU machine in pieces (bench/gpu/warp_wheels.sh, warp_piece.sh): the
pieces fit a call beside the checkout, join into the packed file bit for bit, unpack into an
importable tree without the CPU compiler, and a missing or damaged piece is refused by name."""

import os
import subprocess
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FAKE_WARP = """__version__ = "0.0-test"
LOG_WARNING = 2
class config:
    log_level = 0
def init():
    pass
def get_cuda_device_count():
    return 1
"""


@pytest.fixture()
def wheel(tmp_path):
    """A wheel shaped like warp-lang's: the package, a 2.5 MB binary that does not compress, the CPU
    compiler, examples and tests (the last three stay behind)."""
    path = tmp_path / "warp_lang-0.0-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("warp/__init__.py", FAKE_WARP)
        z.writestr("warp/bin/warp.so", os.urandom(2_500_000))
        z.writestr("warp/bin/warp-clang.so", os.urandom(1000))
        z.writestr("warp/examples/example.py", "")
        z.writestr("warp/tests/test_x.py", "")
        z.writestr("warp_lang-0.0.dist-info/METADATA", "Name: warp-lang\n")
    return path


def sh(script: str, *args: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(ROOT / "bench/gpu" / script), *args], cwd=ROOT, env={**os.environ, **env},
                          capture_output=True, text=True, timeout=120)


def test_pieces_fit_a_call_join_and_unpack_without_the_cpu_compiler(wheel, tmp_path):
    env = {"WARP_PIECES": str(tmp_path / "pieces"), "WARP_PARTS": str(tmp_path / "parts"),
           "WARP_SITE": str(tmp_path / "site"), "PIECE_MIB": "1"}
    r = sh("warp_wheels.sh", str(wheel), env=env)
    assert r.returncode == 0, r.stderr
    parts = sorted((tmp_path / "pieces").glob("part*"))
    assert len(parts) == 3  # 2.5 MB of noise in pieces of 1 MiB
    assert all((p / "piece").stat().st_size <= 1 << 20 for p in parts)
    for i in (1, 2):
        r = sh("warp_piece.sh", str(i), env=env)
        assert r.returncode == 0, r.stdout
        assert not (tmp_path / "site").exists()
    r = sh("warp_piece.sh", "3", env=env)
    assert r.returncode == 0, r.stdout
    assert "sha256 ok" in r.stdout and "CUDA devices: 1" in r.stdout
    site = tmp_path / "site"
    assert (site / "warp/bin/warp.so").stat().st_size == 2_500_000
    assert not (site / "warp/bin/warp-clang.so").exists()
    assert not (site / "warp/examples").exists() and not (site / "warp/tests").exists()
    assert (site / "warp_lang-0.0.dist-info/METADATA").exists()


def test_a_damaged_or_missing_piece_is_named(wheel, tmp_path):
    env = {"WARP_PIECES": str(tmp_path / "pieces"), "WARP_PARTS": str(tmp_path / "parts"),
           "WARP_SITE": str(tmp_path / "site"), "PIECE_MIB": "1"}
    assert sh("warp_wheels.sh", str(wheel), env=env).returncode == 0
    r = sh("warp_piece.sh", "2", env=env)  # piece 1 never came: a fresh machine
    assert r.returncode == 4 and "piece 1 is missing" in r.stdout
    piece = tmp_path / "pieces/part1/piece"
    data = bytearray(piece.read_bytes())
    data[100] ^= 0xFF
    piece.write_bytes(bytes(data))
    r = sh("warp_piece.sh", "1", env=env)
    assert r.returncode == 4 and "piece 1 is damaged" in r.stdout
    r = sh("warp_piece.sh", "0", env=env)
    assert r.returncode == 2 and "usage" in r.stdout
    assert not (tmp_path / "site").exists()


def test_a_piece_larger_than_a_call_leaves_room_for_is_refused(wheel, tmp_path):
    r = sh("warp_wheels.sh", str(wheel), env={"WARP_PIECES": str(tmp_path / "pieces"), "PIECE_MIB": "64"})
    assert r.returncode == 2 and "PIECE_MIB=64 is out of range" in r.stderr
    assert not (tmp_path / "pieces").exists()
