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
from robot.observation import ACTUATOR_NAMES, DEFAULT_LAYOUT, NUM_JOINTS, ObsLayout

log = logging.getLogger(__name__)

DEPLOY_FILE = "deploy.toml"
POLICY_FILE = "policy.onnx"
MANIFEST_FILE = "manifest.json"
MODEL_DIR = "model"
INPUT_NAME = "obs"
OUTPUT_NAME = "action"
MANIFEST_DIGEST_KEY = "manifest_sha256"
VERSION_KEYS = ("python", "numpy", "dogger-codesign", "onnx", "onnxruntime")
CONTRACT = "dogger-policy-1"


# ----- the ONNX contract (metadata_props of policy.onnx) --------------------------------------------
def onnx_contract(hidden: list[int] | None = None, layout: ObsLayout = DEFAULT_LAYOUT) -> dict[str, str]:
    """What the runtime assumes of policy.onnx, as the string pairs kept in its metadata_props (`layout`:
    the observation of the policy's design space, `layout_for`; the thesis's is DEFAULT_LAYOUT)."""
    out = {
        "dogger.contract": CONTRACT,
        "dogger.input": INPUT_NAME,
        "dogger.input_dtype": "float32",
        "dogger.input_shape": f"[N, {layout.size}]",
        "dogger.output": OUTPUT_NAME,
        "dogger.output_dtype": "float32",
        "dogger.output_shape": f"[N, {NUM_JOINTS}]",
        "dogger.output_range": "[-1, 1] (tanh); q_des = standing_pose + scale * action",
        "dogger.actuators": ",".join(ACTUATOR_NAMES),
        "dogger.observation": json.dumps(layout.to_dict(), separators=(",", ":")),
        "dogger.history_order": "newest_first",
        "dogger.normaliser": "clip((obs - mean) / std, -5, 5)",
    }
    if hidden is not None:
        out["dogger.network"] = json.dumps({"hidden": hidden, "activation": "silu",
                                            "output": f"{2 * NUM_JOINTS} (means, scales; means kept)"})
    return out


def contract_doc(contract: dict[str, str]) -> str:
    """The model's doc_string: the contract in words."""
    layout = json.loads(contract["dogger.observation"])
    blocks = ", ".join(f"{n} ({k})" for n, k in zip(layout["names"], layout["sizes"]))
    net = json.loads(contract.get("dogger.network", "{}"))
    return (f"Dogger locomotion policy ({contract['dogger.contract']}). Input {contract['dogger.input']!r} "
            f"{contract['dogger.input_dtype']} {contract['dogger.input_shape']}: {layout['history']} steps of "
            f"the {layout['version']} observation, newest first, each {blocks}; normalised inside as "
            f"{contract['dogger.normaliser']}. MLP hidden {net.get('hidden')} with SiLU (x*sigmoid(x)). "
            f"Output {contract['dogger.output']!r} {contract['dogger.output_dtype']} "
            f"{contract['dogger.output_shape']} = tanh of the first 12 of the last layer, in actuator order "
            f"{contract['dogger.actuators']}.")


def check_contract(path: Path, session: Any, input_size: int, layout: ObsLayout = DEFAULT_LAYOUT) -> dict[str, str]:
    """The ONNX's metadata says what the runtime assumes of a policy of observation `layout` (BundleError
    naming the key otherwise)."""
    meta = dict(session.get_modelmeta().custom_metadata_map)
    want = onnx_contract(layout=layout)
    missing = sorted(set(want) - set(meta))
    if missing:
        raise BundleError(f"{path}: metadata lacks the policy contract ({', '.join(missing)}); "
                          "re-export it with `dogger bundle`")
    for key, value in want.items():
        if meta[key] != value:
            raise BundleError(f"{path}: metadata {key} = {meta[key]!r}, the runtime needs {value!r}")
    kinds = {"input": session.get_inputs()[0].type, "output": session.get_outputs()[0].type}
    for side, kind in kinds.items():
        if kind != "tensor(float)":
            raise BundleError(f"{path}: {side} is {kind}, the contract says float32")
    if layout.size != input_size:
        raise BundleError(f"{path}: the contract's input is {layout.size} wide, deploy.toml {input_size}")
    return meta


# ----- manifest.json ----------------------------------------------------------------------------------
def manifest_digest(manifest: dict[str, Any]) -> str:
    """sha256 over the manifest's canonical JSON, its own digest key left out."""
    body = {k: v for k, v in manifest.items() if k != MANIFEST_DIGEST_KEY}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def manifest_text(manifest: dict[str, Any]) -> str:
    """The one way manifest.json is written (anything else is refused)."""
    return json.dumps(manifest, indent=2, allow_nan=False) + "\n"


# What a manifest records of the design space beside its box (geometry.space.DesignSpace.record):
# bundles written before design spaces existed have the box alone.
SPACE_RECORD_KEYS = ("name", "sha256", "file")
# ... and the parameter names, in vector order (bundles written before they were recorded lack them).
PARAMETERS_KEY = "parameters"


def _numbers(value: Any, n: int) -> bool:
    return (isinstance(value, list) and len(value) == n
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))


def verify_manifest_fields(root: Path, manifest: dict[str, Any], config: DeployConfig) -> None:
    """The manifest's own fields: its digest, the design inside its box and equal to deploy.toml's, the
    observation layout, the versions."""
    where = root / MANIFEST_FILE
    design, space = manifest.get("design"), manifest.get("design_space")
    d = config.design
    n = len(d.vector)
    if not _numbers(design, n):
        what = "[λ1, λ2, λ3, ø, o]" if not d.over_space else f"over {', '.join(d.parameters)}"
        raise BundleError(f"{where}: design must be {n} numbers {what} (as deploy.toml design.vector), got {design!r}")
    allowed = {"low", "high", PARAMETERS_KEY, *SPACE_RECORD_KEYS}
    if (not isinstance(space, dict) or not {"low", "high"} <= set(space) <= allowed
            or not _numbers(space["low"], n)
            or not _numbers(space["high"], n) or not all(lo < hi for lo, hi in zip(space["low"], space["high"]))
            or not all(isinstance(space[k], str) and space[k] for k in SPACE_RECORD_KEYS if k in space)
            or (PARAMETERS_KEY in space and not (isinstance(space[PARAMETERS_KEY], list)
                                                 and len(space[PARAMETERS_KEY]) == n
                                                 and all(isinstance(x, str) and x for x in space[PARAMETERS_KEY])))):
        raise BundleError(f"{where}: design_space must be {{'low': {n} numbers, 'high': {n} larger numbers}} "
                          f"and optionally the space's {', '.join(SPACE_RECORD_KEYS)} (strings) and "
                          f"{PARAMETERS_KEY} ({n} names)")
    if d.over_space:
        recorded = {"name": space.get("name"), PARAMETERS_KEY: space.get(PARAMETERS_KEY),
                    "low": space["low"], "high": space["high"]}
        told = {"name": d.space, PARAMETERS_KEY: list(d.parameters), "low": list(d.low), "high": list(d.high)}
        for key in recorded:
            if recorded[key] != told[key]:
                raise BundleError(f"{where}: design_space {key} {recorded[key]!r} differs from deploy.toml "
                                  f"design.{'space' if key == 'name' else key} {told[key]!r}")
    outside = [i for i, (v, lo, hi) in enumerate(zip(design, space["low"], space["high"])) if not lo <= v <= hi]
    if outside:
        raise BundleError(f"{where}: design {design} lies outside the design space at entries {outside} "
                          f"(low {space['low']}, high {space['high']})")
    if any(abs(a - b) > 1e-9 for a, b in zip(design, config.design.vector)):
        raise BundleError(f"{where}: design {design} differs from deploy.toml design.vector "
                          f"{list(config.design.vector)}")
    if manifest.get("observation") != config.observation.to_dict():
        raise BundleError(f"{where}: observation {manifest.get('observation')!r} differs from deploy.toml's "
                          f"and this runtime's layout {config.observation.to_dict()}")
    versions = manifest.get("versions")
    if (not isinstance(versions, dict) or set(versions) != set(VERSION_KEYS)
            or not all(isinstance(v, str) and v for v in versions.values())):
        raise BundleError(f"{where}: versions must map exactly {', '.join(VERSION_KEYS)} to version strings")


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
    digest = manifest.get(MANIFEST_DIGEST_KEY)
    if not isinstance(digest, str):
        raise BundleError(f"{path}: no {MANIFEST_DIGEST_KEY} (written by an older dogger?); "
                          "re-run `dogger bundle`")
    try:
        actual = manifest_digest(manifest)
    except ValueError as exc:  # NaN or infinity
        raise BundleError(f"{path}: {exc}") from None
    if actual != digest:
        raise BundleError(f"{path}: its own checksum does not match (recorded {digest[:12]}…, "
                          f"contents {actual[:12]}…): the manifest was changed")
    if path.read_bytes() != manifest_text(manifest).encode():
        raise BundleError(f"{path}: not in the form dogger writes (changed by hand or damaged)")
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


def _session(path: Path, threads: int | None = None) -> Any:
    """A CPU session without onnxruntime's "EP Error ... Falling back" banner (there is nothing to fall
    back to: the CPU provider is the only one asked for) and without its own error log lines (the
    failure comes back as the exception)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 4  # fatal only
    if threads is not None:
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"], enable_fallback=0)


def check_onnx(path: Path, input_size: int, output_size: int = NUM_JOINTS, *, contract: bool = True,
               layout: ObsLayout = DEFAULT_LAYOUT) -> None:
    """The ONNX loads in onnxruntime, carries the policy contract of observation `layout` in its metadata
    (`contract`), takes [N, input_size] float32 'obs' and gives [N, output_size] 'action'."""
    try:
        session = _session(path)
    except Exception as exc:  # onnxruntime raises its own exception types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BundleError(f"{path}: onnxruntime cannot load it: {first}") from None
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
    if contract:
        check_contract(path, session, input_size, layout)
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
    verify_manifest_fields(root, manifest, config)
    model = root / config.model.file
    if not model.is_file():
        raise BundleError(f"{model}: missing (deploy.toml model.file)")
    if not model.resolve().is_relative_to(root.resolve()):
        raise BundleError(f"deploy.toml: model.file {config.model.file!r} leaves the bundle")
    if check_policy:
        check_onnx(root / POLICY_FILE, config.observation.size, layout=config.observation)
    return Bundle(root=root, config=config, manifest=manifest)


class OnnxPolicy:
    """The bundle's policy in onnxruntime: (540,) float observation -> (12,) action."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        self.session = _session(Path(path), threads)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32).reshape(1, -1)
        return self.session.run([OUTPUT_NAME], {INPUT_NAME: x})[0][0].astype(np.float64)
