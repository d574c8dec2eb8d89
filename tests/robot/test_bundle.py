"""Bundle writing (codesign.bundle) and loading/verification (robot.bundle)."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from codesign.bundle import build_onnx, deploy_config, deploy_params_from_spec, numpy_policy, write_bundle
from robot.bundle import OnnxPolicy, checksums, load_bundle
from robot.deploy_config import DeployConfig
from robot.errors import BundleError


def remanifest(root: Path) -> None:
    """Recompute the manifest checksums, so a test isolates the fault it plants."""
    from robot.bundle import MANIFEST_DIGEST_KEY, manifest_digest, manifest_text

    m = json.loads((root / "manifest.json").read_text())
    m["files"] = checksums(root)
    m[MANIFEST_DIGEST_KEY] = manifest_digest(m)
    (root / "manifest.json").write_text(manifest_text(m))


def test_onnx_matches_numpy_on_1000_random_observations(tmp_path, kit):
    arrays = kit.policy_arrays(seed=3, hidden=(128, 128, 128, 128), last_scale=0.5)
    path = tmp_path / "p.onnx"
    path.write_bytes(build_onnx(arrays))
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    obs = np.random.default_rng(0).normal(0, 3, (1000, 540)).astype(np.float32)
    got = sess.run(["action"], {"obs": obs})[0]
    want = numpy_policy(arrays, obs)
    assert got.shape == (1000, 12)
    assert np.max(np.abs(got - want)) < 1e-5
    assert np.max(np.abs(want)) > 0.3  # the check is not on a near-constant output
    assert np.allclose(OnnxPolicy(path)(obs[7]), want[7], atol=1e-5)


def test_normaliser_clip_is_inside_the_graph(kit):
    arrays = kit.policy_arrays(seed=1)
    far = np.asarray(arrays["obs_mean"]) + 100 * np.asarray(arrays["obs_std"])
    at_clip = np.asarray(arrays["obs_mean"]) + 5 * np.asarray(arrays["obs_std"])
    assert np.allclose(numpy_policy(arrays, far), numpy_policy(arrays, at_clip))


def test_written_bundle_loads_and_round_trips(make_bundle):
    root = make_bundle(design=(0.86, 1.02, 1.28, 33.0, 6.0))
    b = load_bundle(root)
    assert sorted(b.manifest["files"]) == ["deploy.toml", "model/scene.xml", "policy.onnx"]
    assert b.config.design.vector == (0.86, 1.02, 1.28, 33.0, 6.0)
    assert b.config.control.rate_hz == 50.0 and b.config.can.host_id == 0xFD
    assert b.model_path.name == "scene.xml"
    assert DeployConfig.from_toml(b.config.to_toml()) == b.config
    assert b.manifest["versions"]["onnxruntime"] and b.manifest["observation"]["history"] == 15


def test_wrong_checksum_refuses(make_bundle):
    root = make_bundle()
    with (root / "policy.onnx").open("ab") as fh:
        fh.write(b"\0")
    with pytest.raises(BundleError, match=r"policy.onnx: checksum mismatch"):
        load_bundle(root)


def test_missing_and_extra_files_refuse(make_bundle):
    root = make_bundle()
    (root / "notes.txt").write_text("hi")
    with pytest.raises(BundleError, match="not in the manifest: notes.txt"):
        load_bundle(root)
    (root / "notes.txt").unlink()
    (root / "model" / "scene.xml").unlink()
    with pytest.raises(BundleError, match="scene.xml: listed in the manifest but missing"):
        load_bundle(root)
    (root / "manifest.json").unlink()
    with pytest.raises(BundleError, match="manifest.json: missing"):
        load_bundle(root)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["control"].update(gain=3.0), r"unknown key\(s\) gain in \[control\]"),
    (lambda d: d.update(extra={}), r"unknown table\(s\) extra"),
    (lambda d: d["control"].update(kp=[20.0] * 11), "control.kp must have 12 values, got 11"),
    (lambda d: d["control"].update(rate_hz="50"), "control.rate_hz must be a finite number"),
    (lambda d: d["can"].update(motor_ids=[[1, 2, 3]] * 3), "can.motor_ids must be 4 lists"),
    (lambda d: d["can"].update(position_range=10.0), "can.position_range"),
    (lambda d: d["action"].pop("scale"), "action.scale is missing"),
    (lambda d: d.pop("control"), r"table \[control\] is missing"),
    (lambda d: d["observation"].update(history=10), r"\[observation\].*differs"),
    (lambda d: d["action"].update(standing_pose=[3.0] * 12), r"action.standing_pose\[0\] = 3.0 outside"),
    (lambda d: d["can"].update(motor_sign=[2.0] * 12), "motor_sign values must be 1 or -1"),
])
def test_malformed_deploy_toml_refuses(make_bundle, edit, message):
    root = make_bundle()
    data = tomllib.loads((root / "deploy.toml").read_text())
    edit(data)
    import tomli_w

    (root / "deploy.toml").write_text(tomli_w.dumps(data))
    remanifest(root)
    with pytest.raises(BundleError, match=message):
        load_bundle(root)


def test_onnx_of_the_wrong_size_refuses(make_bundle):
    import onnx
    from onnx import TensorProto, helper

    root = make_bundle()

    def model(n_in, n_out):
        g = helper.make_graph([helper.make_node("MatMul", ["obs", "w"], ["action"])], "g",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", n_in])],
                              [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", n_out])],
                              initializer=[onnx.numpy_helper.from_array(np.zeros((n_in, n_out), np.float32), "w")])
        m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
        m.ir_version = 8
        return m.SerializeToString()

    (root / "policy.onnx").write_bytes(model(539, 12))
    remanifest(root)
    with pytest.raises(BundleError, match=r"input shape \['N', 539\] must be \[N, 540\]"):
        load_bundle(root)
    (root / "policy.onnx").write_bytes(model(540, 11))
    remanifest(root)
    with pytest.raises(BundleError, match="output shape"):
        load_bundle(root)
    (root / "policy.onnx").write_bytes(b"not an onnx file")
    remanifest(root)
    with pytest.raises(BundleError, match="cannot load"):
        load_bundle(root)


def test_write_bundle_is_atomic_and_refuses_existing(tmp_path, mjcf_dir, make_bundle, kit):
    bad = kit.policy_arrays()
    bad["layers"][-1] = {"w": np.zeros((32, 12)), "b": np.zeros(12)}
    with pytest.raises(BundleError, match="24 wide"):
        write_bundle(bad, (1, 1, 1, 0, 0), kit.deploy_params(), mjcf_dir, tmp_path / "out")
    with pytest.raises(BundleError, match=r"action.scale must have 12 values"):
        write_bundle(kit.policy_arrays(), (1, 1, 1, 0, 0), kit.deploy_params(action={"scale": [0.5]}), mjcf_dir, tmp_path / "out")
    assert not any(p.name.startswith((".out", "out")) for p in tmp_path.iterdir())
    root = make_bundle("out")
    with pytest.raises(BundleError, match="exists"):
        make_bundle("out")
    first = (root / "policy.onnx").read_bytes()
    write_bundle(kit.policy_arrays(seed=9), (1, 1, 1, 0, 0), kit.deploy_params(), mjcf_dir, root, overwrite=True)
    assert (root / "policy.onnx").read_bytes() != first
    load_bundle(root)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mjcf", "out"]


def test_policy_arrays_are_validated(kit):
    arrays = kit.policy_arrays()
    with pytest.raises(BundleError, match="obs_std must be positive"):
        numpy_policy(dict(arrays, obs_std=np.zeros(540)), np.zeros(540))
    with pytest.raises(BundleError, match="activation"):
        numpy_policy(dict(arrays, activation="relu"), np.zeros(540))
    with pytest.raises(BundleError, match=r"layers\[1\]"):
        numpy_policy(dict(arrays, layers=[arrays["layers"][0], arrays["layers"][0]]), np.zeros(540))


def test_deploy_params_from_spec_standing_pose():
    pytest.importorskip("geometry")
    from geometry.design import Design
    from geometry.spec import default_spec

    d, spec = Design.named("d1star"), default_spec()
    cfg = deploy_config(d.as_vector(), deploy_params_from_spec(d))
    pose = np.array(cfg.action.standing_pose).reshape(4, 3)
    assert np.allclose(pose[:, 1] - pose[:, 2], 1.75)  # the standing knee flexion of the spec
    assert np.allclose(pose[:, 0], 0.0)
    assert cfg.action.scale == tuple(spec.actuator["action_scale"]) * 4
    assert cfg.control.kp == tuple(spec.actuator["kp"]) * 4 and cfg.control.kd == tuple(spec.actuator["kd"]) * 4
    assert cfg.action.lower[1] == spec.joint_ranges["hip_pitch"][0]
