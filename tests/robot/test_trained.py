"""Issue 29 item 3: `robot check` judges settings against what the policy was trained with (deploy.toml
[trained], written by `dogger bundle`: Tab. V's Kp/Kd randomisation around the nominal gains, ...).
Outside it `robot check` and `robot run` refuse unless --accept-untrained-gains, naming each entry, value
and trained range; `robot sim` says so first."""

import pytest
from typer.testing import CliRunner

from codesign.bundle import deploy_config, deploy_params_from_spec, write_bundle
from codesign.cli import app
from robot.errors import BundleError
from robot.trained import describe, untrained_settings

runner = CliRunner()
ISSUE_GAINS = {"kp": [500.0] * 12, "kd": [0.0] * 12}  # issue 29: inside 0..500 / 0..5, checked "ok"
SCHEDULE = "[[schedule]]\nt = 0\nvx = 0.2\nvy = 0\nyaw = 0\n[[schedule]]\nt = 0.3\nvx = 0\nvy = 0\nyaw = 0\n"


def one_line(text: str) -> str:
    return " ".join(text.split())


def test_the_issues_gains_are_refused_by_check_naming_entry_value_and_range(make_bundle):
    root = make_bundle(control=ISSUE_GAINS)
    result = runner.invoke(app, ["robot", "check", str(root), "--emulate"])
    assert result.exit_code == 2, result.output
    err = one_line(result.stderr)
    assert "24 setting(s) outside what the policy was trained with" in err
    assert "control.kp[1,4,7,10] = 500 (hip_pitch of FL, FR, RL, RR), trained [17.5, 22.5]" in err
    assert "control.kd[2,5,8,11] = 0 (knee_motor of FL, FR, RL, RR), trained [0.3, 0.85]" in err
    assert "--accept-untrained-gains" in err
    assert result.stderr.count("error:") == 1 and "Traceback" not in result.output
    assert "every motor answers" not in result.output  # refused before any motor is probed

    ok = runner.invoke(app, ["robot", "check", str(root), "--emulate", "--accept-untrained-gains"])
    assert ok.exit_code == 0, ok.output
    assert "warning: --accept-untrained-gains: 24 setting(s)" in one_line(ok.stderr)
    assert "every motor answers" in ok.stdout


def test_a_trained_bundle_checks_ok(make_bundle):
    result = runner.invoke(app, ["robot", "check", str(make_bundle(control={"kp": [22.0] * 12, "kd": [0.85] * 12}))])
    assert result.exit_code == 0, result.output
    assert "gains and limits within what the policy was trained with (deploy.toml [trained])" in one_line(result.stdout)


def test_run_refuses_before_opening_any_bus(make_bundle, tmp_path):
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)
    root = make_bundle(control=ISSUE_GAINS)
    result = runner.invoke(app, ["robot", "run", str(root), "--can", "nocan0,nocan1,nocan2,nocan3", "--schedule",
                                 str(sched), "--other-legs"])
    assert result.exit_code == 2
    err = one_line(result.stderr)
    assert "`robot run` refuses them" in err and "control.kp[0,3,6,9] = 500" in err
    assert "nocan0" not in err  # the channels were never opened
    accepted = runner.invoke(app, ["robot", "run", str(root), "--can", "nocan0,nocan1,nocan2,nocan3", "--schedule",
                                   str(sched), "--other-legs", "--accept-untrained-gains"])
    assert accepted.exit_code == 2 and "nocan0" in one_line(accepted.stderr)  # past the judge: the buses


def test_sim_says_so_first(make_bundle, tmp_path):
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)
    result = runner.invoke(app, ["robot", "sim", str(make_bundle(control={"kp": [30.0] * 12})), "--schedule",
                                 str(sched), "--seconds", "0.2"])
    assert result.exit_code == 0, result.output
    first = one_line(result.output.split("simulated")[0])
    assert first.startswith("warning: 12 setting(s) outside what the policy was trained with: "
                            "control.kp[0,3,6,9] = 30 (hip_abduction of FL, FR, RL, RR), trained [17.5, 22.5]")


def test_a_bundle_that_records_no_training_is_refused(make_bundle):
    result = runner.invoke(app, ["robot", "check", str(make_bundle(trained=None))])
    assert result.exit_code == 2
    assert "no [trained] table" in one_line(result.stderr) and "re-run `dogger bundle`" in one_line(result.stderr)


@pytest.mark.parametrize("tables, entries", [
    ({"control": {"torque_limit": 8.0}}, ["control.torque_limit = 8, trained 12"]),
    ({"control": {"rate_hz": 100.0}}, ["control.rate_hz = 100, trained 50"]),
    ({"spring": {"gain": 0.5}}, ["spring.gain = 0.5, trained 1"]),
    ({"action": {"scale": [0.4, 0.5, 1.2] * 3 + [0.4, 0.7, 1.2]}}, ["action.scale[10] (RR_hip_pitch) = 0.7, trained 0.5"]),
    ({"action": {"upper": [0.8, 2.2, 0.6] * 3 + [0.9, 2.2, 0.6]}},
     ["action.upper[9] (RR_hip_abduction) = 0.9, trained [-0.8, 0.8]"]),
    ({"action": {"upper": [0.8, 2.0, 0.6] * 4}}, []),  # a narrower bound is a tighter limit, not untrained
    ({"control": {"kp": [17.5] * 12, "kd": [0.85] * 12}}, []),  # the ends of Tab. V's ranges
])
def test_each_entry_is_judged(kit, tables, entries):
    found = untrained_settings(deploy_config((1.0, 1.0, 1.0, 0.0, 0.0), kit.deploy_params(**tables)))
    assert [str(u) for u in found] == entries


def test_dogger_bundle_records_tab_v_around_the_spec_gains():
    from geometry.design import Design

    d = Design.parse("d1n")
    cfg = deploy_config(d.as_vector(), deploy_params_from_spec(d))
    t = cfg.trained
    assert t.kp_low[:3] == (27.5, 37.5, 37.5) and t.kp_high[:3] == (32.5, 42.5, 42.5)  # spec 30/40/40 ± 2.5
    assert t.kd_low[:3] == (0.6, 0.8, 0.8) and t.kd_high[:3] == (1.15, 1.35, 1.35)  # spec 0.8/1/1 −0.2 +0.35
    assert (t.torque_limit, t.rate_hz, t.spring_gain) == (12.0, 50.0, 1.0)
    assert untrained_settings(cfg) == []
    bad = dict(deploy_params_from_spec(d), control=dict(deploy_params_from_spec(d)["control"], **ISSUE_GAINS))
    assert describe(untrained_settings(deploy_config(d.as_vector(), bad))).startswith("24 setting(s)")


def test_a_value_the_protocol_cannot_carry_is_refused_naming_entry_and_value(kit, mjcf_dir, tmp_path):
    params = kit.deploy_params(control={"kp": [20.0] * 4 + [-30.0] + [20.0] * 7})
    with pytest.raises(BundleError, match=r"control\.kp\[4\] = -30 \(FR_hip_pitch\) outside 0\.\.500"):
        deploy_config((1.0, 1.0, 1.0, 0.0, 0.0), params)
    with pytest.raises(BundleError, match=r"control\.kd\[11\] = 7 \(RR_knee_motor\) outside 0\.\.5"):
        deploy_config((1.0, 1.0, 1.0, 0.0, 0.0), kit.deploy_params(control={"kd": [0.5] * 11 + [7.0]}))
    with pytest.raises(BundleError, match=r"control\.kp\[4\] = -30"):
        write_bundle(kit.policy_arrays(), (1.0, 1.0, 1.0, 0.0, 0.0), params, mjcf_dir, tmp_path / "b")
    assert not (tmp_path / "b").exists()  # nothing half-written


def test_the_bundle_records_the_randomisation_the_policy_was_trained_with(tmp_path):
    """A run folder's config.toml [env] decides the [trained] ranges (not the thesis's defaults)."""
    pytest.importorskip("jax")
    from codesign.bundle import deploy_params_from_spec, training_env
    from geometry import Design

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.toml").write_text("[env]\nkp_offset = [-5.0, 5.0]\nkd_offset = [-0.1, 0.1]\n")
    for where in (run, run / "checkpoints" / "checkpoint_00000001.ckpt"):
        env = training_env(where)
        assert tuple(env.kp_offset) == (-5.0, 5.0) and tuple(env.kd_offset) == (-0.1, 0.1)
    trained = deploy_params_from_spec(Design.named("d1n"), env=training_env(run))["trained"]
    assert trained["kp_low"][1] == pytest.approx(40.0 - 5.0) and trained["kp_high"][1] == pytest.approx(45.0)
    assert trained["kd_low"][2] == pytest.approx(0.9) and trained["kd_high"][2] == pytest.approx(1.1)
    default = deploy_params_from_spec(Design.named("d1n"), env=training_env(tmp_path / "nowhere"))["trained"]
    assert default["kp_low"][1] == pytest.approx(37.5)  # Tab. V's ±2.5 when no run config says otherwise
