"""Offscreen renders of designs with MuJoCo's renderer, in a child process.

MuJoCo picks its OpenGL backend from MUJOCO_GL when `mujoco` is first imported, and a study has
imported it long before the report, so the renders run in a child process
(`python -m codesign.study.render JOB.json`) started once per backend to try: MUJOCO_GL if set,
else egl, then osmesa. `render_all` returns which backend worked, or why none did, and the report
says so instead of showing a picture.

A job is JSON: ``{"items": [{"scene": ".../scene.xml", "frames": [[qpos...], ...], "out": "x.png",
"width": 400, "height": 300, "labels": ["t = 2.0 s", ...], "gif": "x.gif", "gif_frames": [[qpos...],
...], "gif_fps": 10, "gif_width": 480, "gif_height": 360}, ...]}``; the frames of one item are tiled
left to right into one PNG, the free camera following the torso, each tile stamped with its label
(optional); with "gif", the "gif_frames" are also written as an animated GIF (Pillow), one frame
per 1/gif_fps s, or each for its "gif_durations_ms" (`gif_durations_ms`: frames at real time).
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


def _stamp(rgb, text: str):
    """The tile with `text` in its top-left corner, white on a dark box (Pillow)."""
    import numpy as np
    from PIL import Image, ImageDraw, ImageFont

    im = Image.fromarray(rgb)
    draw = ImageDraw.Draw(im)
    size = max(12, im.height // 16)
    font = ImageFont.load_default(size=size)
    box = draw.textbbox((0, 0), text, font=font)
    pad = size // 3
    draw.rectangle((0, 0, box[2] + 2 * pad, box[3] + 2 * pad), fill=(30, 30, 30))
    draw.text((pad, pad), text, fill=(255, 255, 255), font=font)
    return np.asarray(im)


def _frames(model, data, renderer, frames) -> list:
    import mujoco
    import numpy as np

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 0.95, 135.0, -18.0
    out = []
    for qpos in frames:
        data.qpos[:] = np.asarray(qpos, dtype=np.float64)
        mujoco.mj_forward(model, data)
        cam.lookat[:] = [data.qpos[0], data.qpos[1], max(float(data.qpos[2]) - 0.05, 0.05)]
        renderer.update_scene(data, camera=cam)
        out.append(renderer.render().copy())
    return out


def _render_job(job: dict) -> None:
    import mujoco
    import numpy as np

    for item in job["items"]:
        model = mujoco.MjModel.from_xml_path(item["scene"])
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, int(item.get("width", 400)),
                                         int(item.get("gif_width", 0)))
        model.vis.global_.offheight = max(model.vis.global_.offheight, int(item.get("height", 300)),
                                          int(item.get("gif_height", 0)))
        data = mujoco.MjData(model)
        w, h = int(item.get("width", 400)), int(item.get("height", 300))
        renderer = mujoco.Renderer(model, h, w)
        tiles = _frames(model, data, renderer, item["frames"])
        renderer.close()
        labels = item.get("labels") or []
        tiles = [_stamp(t, labels[i]) if i < len(labels) else t for i, t in enumerate(tiles)]
        gap = np.full((h, 4, 3), 255, dtype=np.uint8)
        strip = tiles[0]
        for t in tiles[1:]:
            strip = np.concatenate([strip, gap, t], axis=1)
        write_png(item["out"], strip)
        if item.get("gif"):
            from PIL import Image

            gw, gh = int(item.get("gif_width", w)), int(item.get("gif_height", h))
            renderer = mujoco.Renderer(model, gh, gw)
            shots = _frames(model, data, renderer, item["gif_frames"])
            renderer.close()
            glabels = item.get("gif_labels") or []
            shots = [_stamp(t, glabels[i]) if i < len(glabels) else t for i, t in enumerate(shots)]
            images = [Image.fromarray(t).convert("P", palette=Image.Palette.ADAPTIVE, colors=128) for t in shots]
            durations = item.get("gif_durations_ms") or int(round(1000.0 / float(item.get("gif_fps", 10))))
            images[0].save(item["gif"], save_all=True, append_images=images[1:], loop=0,
                           duration=durations, optimize=True)


def gif_durations_ms(times, end: float) -> list[int]:
    """Each frame's duration (ms, whole hundredths of a second as GIF stores them) for frames shown
    at simulated `times` until `end`: frame i lasts to frame i + 1, the last to `end`; rounded so
    that the durations add up to end − times[0] (the GIF plays at real time)."""
    import numpy as np

    t = np.asarray(list(times) + [end], dtype=np.float64) - float(times[0])
    cs = np.round(t * 100.0).astype(int)
    out = [int(10 * d) for d in np.diff(cs)]
    if any(d < 20 for d in out):
        raise ValueError(f"GIF frames {min(out)} ms apart: browsers show frames under 20 ms for 100 ms; "
                         "sample the frames further apart")
    return out


SECONDS_PER_FRAME = 3.0  # allowance per rendered frame (software OpenGL on a loaded 2-core machine)


def render_all(job: dict, job_file: Path, timeout_s: float | None = None) -> tuple[str | None, list[str]]:
    """Render `job` in a child process; (backend that worked or None, one line per failed try).
    The default time limit is 120 s plus `SECONDS_PER_FRAME` per frame of the job."""
    if timeout_s is None:
        frames = sum(len(i["frames"]) + len(i.get("gif_frames") or []) for i in job["items"])
        timeout_s = 120.0 + SECONDS_PER_FRAME * frames
    job_file = Path(job_file)
    job_file.write_text(json.dumps(job))
    tried = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else list(BACKENDS)
    errors: list[str] = []
    for gl in tried:
        root = str(Path(__file__).resolve().parents[2])  # the child runs this very package, wherever cwd is
        env = {**os.environ, "MUJOCO_GL": gl,
               "PYTHONPATH": os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
        if gl in ("egl", "osmesa"):
            env["PYOPENGL_PLATFORM"] = gl
        for item in job["items"]:
            Path(item["out"]).unlink(missing_ok=True)
            if item.get("gif"):
                Path(item["gif"]).unlink(missing_ok=True)
        try:
            proc = subprocess.run([sys.executable, "-m", "codesign.study.render", str(job_file)], env=env,
                                  capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            errors.append(f"MUJOCO_GL={gl}: no answer within {timeout_s:.0f} s")
            continue
        if proc.returncode == 0 and all(Path(i["out"]).is_file() and (not i.get("gif") or Path(i["gif"]).is_file())
                                        for i in job["items"]):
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
