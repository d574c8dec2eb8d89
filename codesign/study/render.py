"""Offscreen renders of designs with MuJoCo's renderer, in a child process.

MuJoCo picks its OpenGL backend from MUJOCO_GL when `mujoco` is first imported, and a study has
imported it long before the report, so the renders run in a child process
(`python -m codesign.study.render JOB.json`) started once per backend to try: MUJOCO_GL if set,
else egl, then osmesa. `render_all` returns which backend worked, or why none did, and the report
says so instead of showing a picture.

A job is JSON: ``{"items": [{"scene": ".../scene.xml", "frames": [[qpos...], ...], "out": "x.png",
"width": 400, "height": 300}, ...]}``; the frames of one item are tiled left to right into one PNG,
the free camera following the torso.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

BACKENDS = ("egl", "osmesa")


def write_png(path: str | Path, rgb) -> None:
    """An 8-bit RGB PNG from an (H, W, 3) uint8 array (zlib only: no imaging library needed)."""
    import numpy as np

    a = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8))
    h, w, _ = a.shape
    raw = b"".join(b"\x00" + a[y].tobytes() for y in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
    Path(path).write_bytes(png)


def _render_job(job: dict) -> None:
    import mujoco
    import numpy as np

    for item in job["items"]:
        model = mujoco.MjModel.from_xml_path(item["scene"])
        data = mujoco.MjData(model)
        w, h = int(item.get("width", 400)), int(item.get("height", 300))
        renderer = mujoco.Renderer(model, h, w)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.distance, cam.azimuth, cam.elevation = 0.95, 135.0, -18.0
        tiles = []
        for qpos in item["frames"]:
            data.qpos[:] = np.asarray(qpos, dtype=np.float64)
            mujoco.mj_forward(model, data)
            cam.lookat[:] = [data.qpos[0], data.qpos[1], max(float(data.qpos[2]) - 0.05, 0.05)]
            renderer.update_scene(data, camera=cam)
            tiles.append(renderer.render().copy())
        renderer.close()
        gap = np.full((h, 4, 3), 255, dtype=np.uint8)
        strip = tiles[0]
        for t in tiles[1:]:
            strip = np.concatenate([strip, gap, t], axis=1)
        write_png(item["out"], strip)


def render_all(job: dict, job_file: Path, timeout_s: float = 300.0) -> tuple[str | None, list[str]]:
    """Render `job` in a child process; (backend that worked or None, one line per failed try)."""
    job_file = Path(job_file)
    job_file.write_text(json.dumps(job))
    tried = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else list(BACKENDS)
    errors: list[str] = []
    for gl in tried:
        env = {**os.environ, "MUJOCO_GL": gl}
        if gl in ("egl", "osmesa"):
            env["PYOPENGL_PLATFORM"] = gl
        for item in job["items"]:
            Path(item["out"]).unlink(missing_ok=True)
        try:
            proc = subprocess.run([sys.executable, "-m", "codesign.study.render", str(job_file)], env=env,
                                  capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            errors.append(f"MUJOCO_GL={gl}: no answer within {timeout_s:.0f} s")
            continue
        if proc.returncode == 0 and all(Path(i["out"]).is_file() for i in job["items"]):
            return gl, errors
        tail = (proc.stderr or proc.stdout).strip().splitlines()
        errors.append(f"MUJOCO_GL={gl}: {tail[-1] if tail else f'exit code {proc.returncode}'}")
    return None, errors


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m codesign.study.render JOB.json", file=sys.stderr)
        return 2
    _render_job(json.loads(Path(argv[0]).read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
