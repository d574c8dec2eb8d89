"""The bundle is evidence of what it is for: a flipped byte anywhere is refused, the manifest's own
fields are checked, and policy.onnx carries its contract (issue 18 item 4, issue 21 item 5)."""

import json

import numpy as np
import onnx
import pytest
from typer.testing import CliRunner

from codesign.cli import app
from robot import bundle as rb
from robot.bundle import BundleError, load_bundle

runner = CliRunner()


def resign(root, edit):
    """Edit manifest.json and give it a valid digest again (a forger's bundle), to test the fields."""
    m = json.loads((root / rb.MANIFEST_FILE).read_text())
    edit(m)
    m[rb.MANIFEST_DIGEST_KEY] = rb.manifest_digest(m)
    (root / rb.MANIFEST_FILE).write_text(rb.manifest_text(m))


def _positions(size, every):
    return sorted(set(range(0, size, every)) | {size - 1})


def test_a_flipped_byte_in_any_file_of_the_bundle_is_refused(make_bundle):
    root = make_bundle()
    load_bundle(root)
    files = sorted(p for p in root.rglob("*") if p.is_file())
    assert {p.relative_to(root).as_posix() for p in files} == {"deploy.toml", "manifest.json", "policy.onnx",
                                                               "model/scene.xml"}
    for path in files:
        original = path.read_bytes()
        # every other byte of the manifest (it has no checksum but its own); 40 positions of the others
        manifest = path.name == rb.MANIFEST_FILE
        every = 2 if manifest else max(len(original) // 40, 1)
        for i in _positions(len(original), every):
            for mask in ((0x01 if i % 4 else 0x20),):  # two kinds of flip (file writes are slow)
                damaged = bytearray(original)
                damaged[i] ^= mask
                path.write_bytes(bytes(damaged))
                with pytest.raises(BundleError):
                    load_bundle(root, check_policy=False)
        path.write_bytes(original)
    load_bundle(root)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["design"].__setitem__(0, 1.5), r"design \[1.5, .*\] lies outside the design space"),
    (lambda m: m.update(design=[0.9, 1.0, 1.0, 0.0, 0.0]), "differs from deploy.toml design.vector"),
    (lambda m: m["observation"].update(history=10), "observation .* differs from deploy.toml"),
    (lambda m: m["versions"].pop("onnxruntime"), "versions must map exactly"),
    (lambda m: m.pop("design_space"), "design_space must be"),
    (lambda m: m["design_space"].update(sha256=7), "design_space must be .* name, sha256, file"),
    (lambda m: m["design_space"].update(colour="red"), "design_space must be"),
])
def test_the_manifest_fields_are_checked_even_with_a_valid_digest(make_bundle, edit, message):
    root = make_bundle()
    resign(root, edit)
    with pytest.raises(BundleError, match=message):
        load_bundle(root, check_policy=False)


def test_a_manifest_without_its_digest_or_rewritten_by_hand_is_refused(make_bundle):
    root = make_bundle()
    m = json.loads((root / rb.MANIFEST_FILE).read_text())
    (root / rb.MANIFEST_FILE).write_text(json.dumps(m))  # same content, other layout
    with pytest.raises(BundleError, match="not in the form dogger writes"):
        load_bundle(root, check_policy=False)
    del m[rb.MANIFEST_DIGEST_KEY]
    (root / rb.MANIFEST_FILE).write_text(rb.manifest_text(m))
    with pytest.raises(BundleError, match="no manifest_sha256"):
        load_bundle(root, check_policy=False)


def test_the_onnx_carries_its_contract(make_bundle):
    root = make_bundle()
    model = onnx.load(str(root / rb.POLICY_FILE))
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["dogger.input"] == "obs" and meta["dogger.input_dtype"] == "float32"
    assert meta["dogger.input_shape"] == "[N, 540]" and meta["dogger.output_shape"] == "[N, 12]"
    assert meta["dogger.history_order"] == "newest_first"
    assert json.loads(meta["dogger.observation"])["names"][0] == "design"
    assert json.loads(meta["dogger.network"]) ["hidden"] == [32, 32]
    assert meta["dogger.actuators"].split(",")[:2] == ["FL_hip_abduction", "FL_hip_pitch"]
    assert "newest first" in model.doc_string and "SiLU" in model.doc_string


@pytest.mark.parametrize("key, value", [("dogger.history_order", "oldest_first"),
                                        ("dogger.observation", '{"version":"dogger-obs-0"}'),
                                        ("dogger.actuators", "FR_hip_abduction")])
def test_an_onnx_whose_contract_differs_is_refused(make_bundle, key, value):
    root = make_bundle()
    model = onnx.load(str(root / rb.POLICY_FILE))
    for p in model.metadata_props:
        if p.key == key:
            p.value = value
    (root / rb.POLICY_FILE).write_bytes(model.SerializeToString())
    resign(root, lambda m: m.update(files=rb.checksums(root)))
    with pytest.raises(BundleError, match=f"metadata {key} = "):
        load_bundle(root)
    model.ClearField("metadata_props")
    (root / rb.POLICY_FILE).write_bytes(model.SerializeToString())
    resign(root, lambda m: m.update(files=rb.checksums(root)))
    result = runner.invoke(app, ["robot", "check", str(root)])
    assert result.exit_code == 2 and "metadata lacks the policy contract" in "".join(result.output.split("\n"))


def test_onnxruntime_prints_no_ep_error_banner_before_the_refusal(make_bundle, monkeypatch, capsys):
    from onnxruntime.capi import onnxruntime_inference_collection as oic

    def broken(self, *args, **kwargs):
        raise RuntimeError("injected: the CPU provider failed")

    root = make_bundle()
    monkeypatch.setattr(oic.InferenceSession, "_create_inference_session", broken)
    capsys.readouterr()
    with pytest.raises(BundleError, match="onnxruntime cannot load it: injected") as info:
        load_bundle(root)
    out = capsys.readouterr()
    assert "EP Error" not in out.out + out.err and "\n" not in str(info.value)


def test_check_prints_the_contract_and_the_design_space(make_bundle):
    result = runner.invoke(app, ["robot", "check", str(make_bundle())], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "contract dogger-policy-1" in result.output and "newest first" in result.output
    assert "inside the design space thesis (sha256 162a8eb410ac)" in result.output


def test_the_manifest_records_the_design_space(make_bundle):
    from geometry.space import default_space

    space = json.loads((make_bundle() / rb.MANIFEST_FILE).read_text())["design_space"]
    assert space == {"low": [0.7, 0.7, 0.7, 0.0, 0.0], "high": [1.3, 1.3, 1.3, 50.0, 10.0],
                     "parameters": ["thigh_scale", "shank_scale", "foot_scale", "wheel_diameter_mm", "spring_offset_mm"],
                     **default_space().record()}
    assert space["name"] == "thesis" and space["file"] == "geometry/spaces/thesis.toml"
    assert space["sha256"] == default_space().sha256


def test_numpy_and_onnx_still_agree_after_the_metadata(make_bundle, kit):
    from codesign.bundle import numpy_policy

    arrays = kit.policy_arrays(seed=5)
    root = make_bundle(arrays=arrays)
    obs = np.random.default_rng(0).normal(size=(4, 540))
    policy = rb.OnnxPolicy(root / rb.POLICY_FILE)
    got = np.stack([policy(o) for o in obs])
    assert np.allclose(got, numpy_policy(arrays, obs), atol=1e-5)
