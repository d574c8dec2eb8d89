"""`dogger`'s persistent JAX compilation cache: where it goes, how it is turned off, that jax uses it."""

import os
import subprocess
import sys
from pathlib import Path

from codesign.cli.compile_cache import ENV, configure, host_key

ROOT = Path(__file__).resolve().parents[2]


def test_the_default_folder_is_under_the_user_cache(tmp_path):
    environ = {"HOME": str(tmp_path)}
    folder = tmp_path / ".cache" / "dogger" / "jax" / host_key()
    assert configure(environ) == str(folder)
    assert environ[ENV] == str(folder) and Path(environ[ENV]).is_dir()
    assert (folder / "host.txt").is_file()
    environ = {"HOME": str(tmp_path), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert configure(environ) == str(tmp_path / "xdg" / "dogger" / "jax" / host_key())


CPU = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx avx2 fma\n\n"


def test_each_host_cpu_gets_its_own_subfolder(tmp_path):
    """XLA:CPU programs are machine code for the compiling CPU's features: a cache folder shared with a
    CPU of other features must not hand them over (issue 18: the 'could lead to SIGILL' screenful)."""
    here, other, same = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    here.write_text(CPU)
    other.write_text(CPU.replace("avx2 fma", "avx2 avx512f avx512bw fma"))  # a Zen 4 with AVX-512
    same.write_text(CPU.replace("fpu sse2 avx avx2 fma", "fma avx2 avx sse2 fpu") + CPU.replace(": 0", ": 1"))
    folders = [configure({"HOME": str(tmp_path)}, cpuinfo=p) for p in (here, other, same)]
    assert folders[0] != folders[1] and folders[0] == folders[2]
    assert all(Path(f).parent == tmp_path / ".cache" / "dogger" / "jax" for f in folders)
    assert "avx512f" in (Path(folders[1]) / "host.txt").read_text()


def test_a_users_choice_wins_and_off_means_none(tmp_path):
    environ = {"HOME": str(tmp_path), ENV: "/somewhere/else"}
    assert configure(environ) == "/somewhere/else" and not (tmp_path / ".cache").exists()
    environ = {"HOME": str(tmp_path), "DOGGER_JAX_CACHE": str(tmp_path / "mine")}
    mine = str(tmp_path / "mine" / host_key())
    assert configure(environ) == mine and environ[ENV] == mine
    environ = {"HOME": str(tmp_path), "DOGGER_JAX_CACHE": "off"}
    assert configure(environ) is None and ENV not in environ


def test_a_folder_that_cannot_be_made_means_no_cache(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    environ = {"HOME": str(tmp_path), "DOGGER_JAX_CACHE": str(blocker / "jax")}
    assert configure(environ) is None and ENV not in environ


def test_jax_compiles_into_the_folder(tmp_path):
    """A fresh process: configure, then jax caches a compiled program there."""
    env = {k: v for k, v in os.environ.items() if k not in (ENV, "DOGGER_JAX_CACHE", "XDG_CACHE_HOME")}
    env |= {"HOME": str(tmp_path), "PYTHONPATH": str(ROOT), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
            "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    code = ("from codesign.cli.compile_cache import configure; configure(); import jax, jax.numpy as jnp; "
            "print(jax.config.jax_compilation_cache_dir); jax.jit(lambda x: jnp.sin(x) * 2)(jnp.ones(3)).block_until_ready()")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    folder = tmp_path / ".cache" / "dogger" / "jax" / host_key()
    assert out.strip().splitlines()[-1] == str(folder)
    assert any(folder.iterdir())  # the compiled program was written
