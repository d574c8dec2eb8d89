"""Load and verify a policy bundle directory.

A bundle holds::

    deploy.toml      robot settings (robot.deploy_config; schema in docs/robot.md)
    policy.onnx      input "obs" [N, 540] float32 -> output "action" [N, 12], normaliser inside
    model/           the MJCF of the design (for the emulator)
    manifest.json    {"format", "files": {relative path: sha256}, "versions": {...}, ...}

`load_bundle` refuses, with a `BundleError` that names the file or key, a bundle with a missing file,
a file that is not in the manifest, a checksum mismatch, a malformed deploy.toml, or an ONNX whose
input size differs from the observation layout or whose output is not 12 wide.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from robot.deploy_config import BUNDLE_FORMAT, DeployConfig
from robot.errors import BundleError
from robot.observation import NUM_JOINTS

log = logging.getLogger(__name__)

DEPLOY_FILE = "deploy.toml"
POLICY_FILE = "policy.onnx"
MANIFEST_FILE = "manifest.json"
MODEL_DIR = "model"
INPUT_NAME = "obs"
OUTPUT_NAME = "action"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def bundle_files(root: Path) -> list[str]:
    """Every file under `root` except the manifest, as sorted POSIX relative paths."""
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()
                  and p.relative_to(root).as_posix() != MANIFEST_FILE)


def checksums(root: Path) -> dict[str, str]:
    return {rel: sha256_file(root / rel) for rel in bundle_files(root)}


def read_manifest(root: Path) -> dict[str, Any]:
    path = root / MANIFEST_FILE
    if not path.is_file():
        raise BundleError(f"{path}: missing")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BundleError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
        raise BundleError(f"{path}: needs a 'files' object of relative path -> sha256")
    if manifest.get("format") != BUNDLE_FORMAT:
        raise BundleError(f"{path}: format must be {BUNDLE_FORMAT!r}, got {manifest.get('format')!r}")
    return manifest


def verify_checksums(root: Path, manifest: dict[str, Any]) -> None:
    """Every listed file exists with its sha256, and no unlisted file is present."""
    listed: dict[str, str] = manifest["files"]
    for rel in (DEPLOY_FILE, POLICY_FILE):
        if rel not in listed:
            raise BundleError(f"{root / MANIFEST_FILE}: does not list {rel}")
    for rel, digest in sorted(listed.items()):
        path = root / rel
        if ".." in Path(rel).parts or Path(rel).is_absolute():
            raise BundleError(f"{root / MANIFEST_FILE}: path {rel!r} leaves the bundle")
        if not path.is_file():
            raise BundleError(f"{path}: listed in the manifest but missing")
        actual = sha256_file(path)
        if actual != digest:
            raise BundleError(
                f"{path}: checksum mismatch (manifest {str(digest)[:12]}…, file {actual[:12]}…)")
    extra = sorted(set(bundle_files(root)) - set(listed))
    if extra:
        raise BundleError(f"{root}: file(s) not in the manifest: {', '.join(extra)}")


def _static_dim(dim: Any) -> int | None:
    return dim if isinstance(dim, int) else None


def check_onnx(path: Path, input_size: int, output_size: int = NUM_JOINTS) -> None:
    """The ONNX loads in onnxruntime, takes [N, input_size] 'obs', gives [N, output_size] 'action'."""
    import onnxruntime as ort

    try:
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise BundleError(f"{path}: onnxruntime cannot load it: {exc}") from None
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
        raise BundleError(f"{path}: needs one input named {INPUT_NAME!r}, has {[i.name for i in inputs]}")
    if not outputs or outputs[0].name != OUTPUT_NAME:
        raise BundleError(f"{path}: first output must be {OUTPUT_NAME!r}, has {[o.name for o in outputs]}")
    shape_in, shape_out = inputs[0].shape, outputs[0].shape
    if len(shape_in) != 2 or _static_dim(shape_in[1]) != input_size:
        raise BundleError(
            f"{path}: input shape {shape_in} must be [N, {input_size}] (the observation layout)")
    if len(shape_out) != 2 or _static_dim(shape_out[1]) not in (None, output_size):
        raise BundleError(f"{path}: output shape {shape_out} must be [N, {output_size}]")
    result = session.run([OUTPUT_NAME], {INPUT_NAME: np.zeros((1, input_size), np.float32)})[0]
    if result.shape != (1, output_size):
        raise BundleError(
            f"{path}: output has shape {result.shape} for one observation, expected (1, {output_size})")
    if not np.all(np.isfinite(result)):
        raise BundleError(f"{path}: output is not finite for a zero observation")


@dataclasses.dataclass(frozen=True)
class Bundle:
    """A verified bundle."""

    root: Path
    config: DeployConfig
    manifest: dict[str, Any]

    @property
    def policy_path(self) -> Path:
        return self.root / POLICY_FILE

    @property
    def model_path(self) -> Path:
        return self.root / self.config.model.file


def load_bundle(path: str | Path, *, check_policy: bool = True) -> Bundle:
    """Verify and load a bundle directory.

    Args:
      path: the bundle directory.
      check_policy: also load the ONNX in onnxruntime and check its shapes.

    Raises:
      BundleError: with the file or key at fault.
    """
    root = Path(path)
    if not root.is_dir():
        raise BundleError(f"{root}: not a bundle directory")
    for rel in (DEPLOY_FILE, POLICY_FILE, MANIFEST_FILE):
        if not (root / rel).is_file():
            raise BundleError(f"{root / rel}: missing")
    manifest = read_manifest(root)
    verify_checksums(root, manifest)
    try:
        text = (root / DEPLOY_FILE).read_text()
    except UnicodeDecodeError:
        raise BundleError(f"{root / DEPLOY_FILE}: not UTF-8 text") from None
    config = DeployConfig.from_toml(text)
    model = root / config.model.file
    if not model.is_file():
        raise BundleError(f"{model}: missing (deploy.toml model.file)")
    if not model.resolve().is_relative_to(root.resolve()):
        raise BundleError(f"deploy.toml: model.file {config.model.file!r} leaves the bundle")
    if check_policy:
        check_onnx(root / POLICY_FILE, config.observation.size)
    return Bundle(root=root, config=config, manifest=manifest)


class OnnxPolicy:
    """The bundle's policy in onnxruntime: (540,) float observation -> (12,) action."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32).reshape(1, -1)
        return self.session.run([OUTPUT_NAME], {INPUT_NAME: x})[0][0].astype(np.float64)
