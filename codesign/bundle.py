"""Write a deployable policy bundle: ONNX policy with its normaliser, deploy.toml, model/, manifest.

The policy graph (onnx.helper, opset 17, IR 8 so TensorRT 8.6 on a Jetson takes it)::

    obs [N, 540] ─ Sub(mean) ─ Div(std) ─ Clip(-5, 5) ─ (Gemm ─ x·Sigmoid(x))*
                 ─ Gemm ─ [:, :12] ─ Tanh ─ action [N, 12]

`policy_arrays` is the trainer's export: ``{"obs_mean": (540,), "obs_std": (540,), "layers": [{"w": (in, out),
"b": (out,)}, ...], "activation": "silu"}``; the last layer is 24 wide (12 action means, 12 scales) and only
the means are kept. `numpy_policy` computes the same function in numpy. The bundle is written to a
temporary sibling directory, verified with `robot.bundle.load_bundle`, then renamed into place, so a
failure leaves nothing behind.
"""

from __future__ import annotations

import datetime as _dt
import logging
import platform
import shutil
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from printable.staging import staged_dir
from robot import bundle as rb
from robot.deploy_config import BUNDLE_FORMAT, DeployConfig
from robot.errors import BundleError
from robot.observation import DEFAULT_LAYOUT, NUM_JOINTS, ObsLayout, layout_for

log = logging.getLogger(__name__)

OBS_CLIP = 5.0
OPSET = 17
IR_VERSION = 8
ACTIVATIONS = ("silu", "swish")


def check_policy_arrays(policy_arrays: Mapping[str, Any],
                        input_size: int = DEFAULT_LAYOUT.size) -> list[tuple[np.ndarray, np.ndarray]]:
    """Validate the trainer's arrays for an input `input_size` wide (a policy of another design space:
    `layout_for(dimension).size`); returns the layers as float32 (w, b). BundleError on any mismatch."""
    keys = {"obs_mean", "obs_std", "layers", "activation"}
    missing, unknown = sorted(keys - set(policy_arrays)), sorted(set(policy_arrays) - keys)
    if missing or unknown:
        raise BundleError(f"policy arrays: missing {missing}, unknown {unknown}; keys: {sorted(keys)}")
    if str(policy_arrays["activation"]).lower() not in ACTIVATIONS:
        raise BundleError(
            f"policy arrays: activation {policy_arrays['activation']!r} not supported; use 'silu'")
    for name in ("obs_mean", "obs_std"):
        a = np.asarray(policy_arrays[name])
        if a.shape != (input_size,) or not np.all(np.isfinite(a)):
            raise BundleError(
                f"policy arrays: {name} must be {input_size} finite numbers, got shape {a.shape}")
    if np.any(np.asarray(policy_arrays["obs_std"]) <= 0):
        raise BundleError("policy arrays: obs_std must be positive")
    layers = policy_arrays["layers"]
    if not isinstance(layers, (list, tuple)) or not layers:
        raise BundleError("policy arrays: layers must be a non-empty list of {'w', 'b'}")
    out, width = [], input_size
    for i, layer in enumerate(layers):
        if not isinstance(layer, Mapping) or set(layer) != {"w", "b"}:
            raise BundleError(f"policy arrays: layers[{i}] must have exactly keys 'w' and 'b'")
        w, b = np.asarray(layer["w"], np.float32), np.asarray(layer["b"], np.float32)
        if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
            raise BundleError(
                f"policy arrays: layers[{i}] w {w.shape} / b {b.shape} do not follow width {width}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise BundleError(f"policy arrays: layers[{i}] holds non-finite values")
        out.append((w, b))
        width = w.shape[1]
    if width != 2 * NUM_JOINTS:
        raise BundleError(
            f"policy arrays: last layer must be {2 * NUM_JOINTS} wide (means, scales), got {width}")
    return out


def _silu(x: np.ndarray) -> np.ndarray:
    return x / (1.0 + np.exp(-x))


def numpy_policy(policy_arrays: Mapping[str, Any], obs: np.ndarray) -> np.ndarray:
    """The bundle's policy in numpy (float64): obs (..., 540; a policy of another design space: its
    layout's size) -> action (..., 12)."""
    layers = check_policy_arrays(policy_arrays, np.shape(obs)[-1])
    mean = np.asarray(policy_arrays["obs_mean"], np.float64)
    std = np.asarray(policy_arrays["obs_std"], np.float64)
    x = np.clip((np.asarray(obs, np.float64) - mean) / std, -OBS_CLIP, OBS_CLIP)
    for i, (w, b) in enumerate(layers):
        x = x @ w.astype(np.float64) + b.astype(np.float64)
        if i < len(layers) - 1:
            x = _silu(x)
    return np.tanh(x[..., :NUM_JOINTS])


def build_onnx(policy_arrays: Mapping[str, Any], layout: ObsLayout = DEFAULT_LAYOUT) -> bytes:
    """The serialized ONNX model of the policy of observation `layout` (imports onnx)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    layers = check_policy_arrays(policy_arrays, layout.size)
    n = layout.size
    inits = [
        numpy_helper.from_array(np.asarray(policy_arrays["obs_mean"], np.float32), "obs_mean"),
        numpy_helper.from_array(np.asarray(policy_arrays["obs_std"], np.float32), "obs_std"),
        numpy_helper.from_array(np.array(-OBS_CLIP, np.float32), "clip_lo"),
        numpy_helper.from_array(np.array(OBS_CLIP, np.float32), "clip_hi"),
        numpy_helper.from_array(np.array([0], np.int64), "slice_start"),
        numpy_helper.from_array(np.array([NUM_JOINTS], np.int64), "slice_end"),
        numpy_helper.from_array(np.array([1], np.int64), "slice_axis"),
    ]
    nodes = [
        helper.make_node("Sub", ["obs", "obs_mean"], ["centred"]),
        helper.make_node("Div", ["centred", "obs_std"], ["scaled"]),
        helper.make_node("Clip", ["scaled", "clip_lo", "clip_hi"], ["h0"]),
    ]
    x = "h0"
    for i, (w, b) in enumerate(layers):
        inits += [numpy_helper.from_array(w, f"w{i}"), numpy_helper.from_array(b, f"b{i}")]
        nodes.append(helper.make_node("Gemm", [x, f"w{i}", f"b{i}"], [f"z{i}"]))
        if i < len(layers) - 1:
            nodes += [helper.make_node("Sigmoid", [f"z{i}"], [f"s{i}"]),
                      helper.make_node("Mul", [f"z{i}", f"s{i}"], [f"h{i + 1}"])]
            x = f"h{i + 1}"
    last = f"z{len(layers) - 1}"
    nodes += [helper.make_node("Slice", [last, "slice_start", "slice_end", "slice_axis"], ["mean"]),
              helper.make_node("Tanh", ["mean"], [rb.OUTPUT_NAME])]
    graph = helper.make_graph(
        nodes, "dogger_policy",
        [helper.make_tensor_value_info(rb.INPUT_NAME, TensorProto.FLOAT, ["N", n])],
        [helper.make_tensor_value_info(rb.OUTPUT_NAME, TensorProto.FLOAT, ["N", NUM_JOINTS])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="dogger-codesign",
                              producer_version=_versions().get("dogger-codesign", "unknown"))
    model.ir_version = IR_VERSION
    hidden = [int(w.shape[1]) for w, _ in layers[:-1]]
    contract = rb.onnx_contract(hidden, layout)
    for key, value in contract.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.doc_string = rb.contract_doc(contract)
    graph.doc_string = model.doc_string
    onnx.checker.check_model(model)
    return model.SerializeToString()


def design_table(design_vector: Any, space: Any = None) -> dict[str, Any]:
    """deploy.toml [design]: the thesis's five numbers alone, or a vector over another design space with
    the space's name, parameter names, sampling box, observation and the five thesis quantities the
    design sets. A vector not of the space's dimension is refused."""
    vector = [float(v) for v in np.asarray(design_vector, dtype=np.float64).reshape(-1)]
    if space is None or space.is_default:
        return {"vector": vector}
    if len(vector) != space.dimension:
        raise BundleError(f"design vector has {len(vector)} numbers; design space {space.name} ({space.file}) "
                          f"takes {space.dimension}: {space.vector_text()}")
    return {"vector": vector, "space": space.name, "parameters": list(space.names),
            "low": [float(v) for v in space.box_low], "high": [float(v) for v in space.box_high],
            "observation": space.observation,
            "quantities": [float(v) for v in space.quantities(np.asarray([vector]))[0]]}


def deploy_config(design_vector: Any, deploy_params: Mapping[str, Any], space: Any = None) -> DeployConfig:
    """deploy.toml contents: `deploy_params` (tables of deploy.toml, without design/observation/format)
    plus the design (over `space`, a geometry DesignSpace; default the thesis's: [λ1, λ2, λ3, ø, o]) and
    the observation layout of its space's dimension; validated."""
    reserved = {"design", "observation", "format"} & set(deploy_params)
    if reserved:
        raise BundleError(
            f"deploy_params must not set {sorted(reserved)}; they come from the design and layout")
    design = design_table(design_vector, space)
    layout = layout_for(len(design["vector"]))
    data = {"format": BUNDLE_FORMAT, "design": design, "observation": layout.to_dict()}
    data.update({k: dict(v) for k, v in deploy_params.items()})
    return DeployConfig.from_dict(data)


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "numpy": np.__version__}
    for dist in ("dogger-codesign", "onnx", "onnxruntime"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "unknown"
    return out


def manifest_design_space(space: Any = None) -> dict[str, Any]:
    """The manifest's design_space entry: the sampling box the design vector lies in and the parameter
    names (vector order: [λ1, λ2, λ3, ø, o] for the thesis's), and the space's name, sha256 and file."""
    from geometry.space import default_space

    space = default_space() if space is None else space
    return {"low": [float(v) for v in space.box_low], "high": [float(v) for v in space.box_high],
            rb.PARAMETERS_KEY: list(space.names), **space.record()}


def write_manifest(root: Path, config: DeployConfig, extra: Mapping[str, Any] | None = None,
                   space: Any = None) -> dict[str, Any]:
    """manifest.json: the design (and the box it must lie in, with its design space's name, sha256 and
    file; default: the thesis's), the observation layout, versions, the sha256 of every file, `extra`
    entries (the model's weighed parts), and its own digest over all of that
    (`robot.bundle.manifest_digest`)."""
    manifest = dict(extra or {}) | {
        "format": BUNDLE_FORMAT,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "design": list(config.design.vector),
        "design_space": manifest_design_space(space),
        "observation": config.observation.to_dict(),
        "versions": _versions(),
        "files": rb.checksums(root),
    }
    manifest[rb.MANIFEST_DIGEST_KEY] = rb.manifest_digest(manifest)
    (root / rb.MANIFEST_FILE).write_text(rb.manifest_text(manifest))
    return manifest


def _model_file(mjcf_dir: Path, deploy_params: Mapping[str, Any]) -> str:
    given = deploy_params.get("model", {}).get("file")
    if given is not None:
        return str(given)
    if (mjcf_dir / "scene.xml").is_file():
        return f"{rb.MODEL_DIR}/scene.xml"
    xmls = sorted(mjcf_dir.glob("*.xml"))
    if len(xmls) != 1:
        raise BundleError(
            f"{mjcf_dir}: no scene.xml and {len(xmls)} .xml files; set deploy_params['model']['file']")
    return f"{rb.MODEL_DIR}/{xmls[0].name}"


def write_bundle(policy_arrays: Mapping[str, Any], design_vector: Any, deploy_params: Mapping[str, Any],
                 mjcf_dir: str | Path, out_dir: str | Path, *, overwrite: bool = False,
                 manifest_extra: Mapping[str, Any] | None = None, space: Any = None) -> Path:
    """Write a bundle directory atomically and return its path.

    Args:
      policy_arrays: the trainer's arrays (see module docstring).
      design_vector: the design over `space` ([λ1, λ2, λ3, ø mm, o mm] for the thesis's; `Design.space_vector`).
      deploy_params: deploy.toml tables (action, control, can, ...) as dicts; see `deploy_params_from_spec`.
      mjcf_dir: the design's MJCF directory, copied to model/.
      out_dir: the bundle directory to create.
      overwrite: replace an existing `out_dir`.
      manifest_extra: more manifest entries (the model's `weighed` printed parts, None if nominal).
      space: the design's geometry DesignSpace (default: the thesis's), recorded in deploy.toml [design]
        (another space than the thesis's) and the manifest; the policy's input is `layout_for(dimension)`.

    Raises:
      BundleError: bad arrays or parameters, or an existing `out_dir` without `overwrite`.
    """
    out, mjcf = Path(out_dir), Path(mjcf_dir)
    if out.exists() and not overwrite:
        raise BundleError(f"{out} exists; pass overwrite=True to replace it")
    if not mjcf.is_dir():
        raise BundleError(f"{mjcf}: MJCF directory not found")
    params = {k: dict(v) for k, v in deploy_params.items()}
    params.setdefault("model", {})["file"] = _model_file(mjcf, deploy_params)
    config = deploy_config(design_vector, params, space)  # refuses a vector not of the space's dimension
    onnx_bytes = build_onnx(policy_arrays, config.observation)
    with staged_dir(out) as tmp:
        shutil.copytree(mjcf, tmp / rb.MODEL_DIR)
        (tmp / rb.POLICY_FILE).write_bytes(onnx_bytes)
        (tmp / rb.DEPLOY_FILE).write_text(config.to_toml())
        write_manifest(tmp, config, manifest_extra, space)
        rb.load_bundle(tmp)
    log.info("bundle written to %s", out)
    return out


TRAINED_RATE_HZ = 50.0  # the policy runs at 50 Hz (codesign.task: control_dt 0.02)
KD_FLOOR = 0.05  # the env keeps a randomised Kd at or above this (codesign/env/quadruped.py `_randomise`)


def trained_table(kp: Any, kd: Any, lower: Any, upper: Any, torque_limit: float, env: Any = None, *,
                  action_scale: Any = None, spring_gain: float = 1.0) -> dict[str, Any]:
    """deploy.toml [trained]: what a policy trained with these nominal settings saw. Kp and Kd per
    joint span the env's Tab. V randomisation around the nominal (kp + U(kp_offset), max(kd +
    U(kd_offset), 0.05)); the torque limit, rate, action scale, q_des bounds and spring gain are the
    training's. `robot check`/`run` refuse settings outside it (robot.trained).

    Args:
      kp, kd, lower, upper: nominal gains and the joint ranges, 12 values each, actuator order.
      torque_limit: the actuators' force range in training, N·m.
      env: the training's codesign.env.config.EnvConfig (default: the thesis's, which the shipped policy
        was trained with).
      action_scale: 12 values (default: the env's action_scale per leg).
      spring_gain: the feed-forward gain of training (1: the policy never sees the spring).
    """
    from codesign.env.config import EnvConfig

    env = EnvConfig() if env is None else env
    kp, kd = np.asarray(kp, float), np.asarray(kd, float)
    scale = list(env.action_scale) * 4 if action_scale is None else list(action_scale)
    off_p, off_d = env.kp_offset, env.kd_offset
    if not env.domain_randomisation:
        off_p = off_d = (0.0, 0.0)
    return {
        "kp_low": [round(float(v), 9) for v in kp + off_p[0]], "kp_high": [round(float(v), 9) for v in kp + off_p[1]],
        "kd_low": [round(float(v), 9) for v in np.maximum(kd + off_d[0], KD_FLOOR)],
        "kd_high": [round(float(v), 9) for v in np.maximum(kd + off_d[1], KD_FLOOR)],
        "torque_limit": float(torque_limit), "rate_hz": TRAINED_RATE_HZ,
        "action_scale": [float(v) for v in scale], "action_lower": [float(v) for v in lower],
        "action_upper": [float(v) for v in upper], "spring_gain": float(spring_gain),
        "source": (f"Tab. V: Kp nominal + U{tuple(off_p)}, Kd nominal + U{tuple(off_d)} (>= {KD_FLOOR}) "
                   "around the robot spec's [actuator] gains; codesign.bundle.trained_table"),
    }


def training_env(policy: Any) -> Any:
    """The EnvConfig a policy was trained with: its run folder's config.toml [env] table (the
    folder of a checkpoint file, or the run folder); the thesis's defaults where there is none."""
    import tomllib
    from pathlib import Path

    from codesign.env.config import EnvConfig

    p = Path(policy)
    for folder in (p, p.parent, p.parent.parent):
        cfg = folder / "config.toml"
        if cfg.is_file():
            return EnvConfig.from_dict(tomllib.loads(cfg.read_text()).get("env"))
    return EnvConfig()


def policy_space(policy: Any) -> Any:
    """The design space a policy was trained on: its run's config.toml [env] design_space, checked
    against the sha256 recorded there (the thesis's for runs written before design spaces existed)."""
    return training_env(policy).space


def check_policy_designs(policy: Any, designs: Any) -> Any:
    """The policy's design space, after refusing (one line, naming both spaces) any design of another."""
    from geometry.errors import DesignSpaceError

    space = policy_space(policy)
    for d in designs:
        if d.space != space:
            raise DesignSpaceError(
                f"{policy}: the policy was trained on design space {space.name} ({space.file}, sha256 "
                f"{space.sha256[:12]}); design {d.label()} is of design space {d.space.name} ({d.space.file}, "
                f"sha256 {d.space.sha256[:12]})")
    return space


def deploy_params_from_spec(design: Any, spec: Any = None, env: Any = None) -> dict[str, Any]:
    """deploy.toml tables for `design` from the robot spec: standing pose (geometry kinematics), PD
    gains, action scales, joint ranges as q_des bounds, spring and power constants, and [trained]: what
    the policy saw in training (`trained_table`).

    Args:
      design: a geometry.Design.
      spec: a geometry RobotSpec (default: the design's, `Design.robot_spec()`: the package's robot_spec.toml).
      env: the policy's training EnvConfig, for its Kp/Kd randomisation (default: the thesis's).
    """
    from geometry.kinematics import LegLengths, standing_pose

    spec = design.robot_spec() if spec is None else spec
    pose = standing_pose(LegLengths.of(design, spec), spec)
    per_leg = [0.0, float(pose.hip_pitch), float(pose.knee_motor)]
    ranges = [spec.joint_ranges[j] for j in ("hip_abduction", "hip_pitch", "knee_motor")]
    act = spec.actuator
    action = {"standing_pose": per_leg * 4, "scale": [float(s) for s in act["action_scale"]] * 4,
              "lower": [float(r[0]) for r in ranges] * 4, "upper": [float(r[1]) for r in ranges] * 4}
    control = {"kp": [float(v) for v in act["kp"]] * 4, "kd": [float(v) for v in act["kd"]] * 4,
               "torque_limit": float(act["peak_torque"])}
    return {
        "action": action,
        "control": control,
        "trained": trained_table(control["kp"], control["kd"], action["lower"], action["upper"],
                                 control["torque_limit"], env),
        "spring": {"c_s": float(spec.spring_stiffness)},
        "energy": {"resistance_ohm": float(act["winding_resistance"]),
                   "torque_constant": float(act["torque_constant"]),
                   "velocity_constant": float(act["velocity_constant"]),
                   "system_power_w": float(spec.system_power)},
    }
