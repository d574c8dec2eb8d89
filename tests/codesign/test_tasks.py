"""Task files: the built-in tasks, their command schedules, and refusals of malformed files."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from codesign.task import COMMAND_BOUNDS, TaskError, load_task, parse_task

VALID = textwrap.dedent(
    """\
    name = "mine"
    episode_steps = 100
    control_dt = 0.02
    penalty = 500.0

    [commands]
    repeat = false

    [[commands.segments]]
    duration_s = 1.0
    vx = 0.3
    vy = 0.0
    yaw = 0.0

    [[commands.segments]]
    duration_s = 1.0
    vx = 0.0
    vy = 0.2
    yaw = 0.5
    """
)


def test_task1_inspection():
    t = load_task("task1")
    assert (t.name, t.episode_steps, t.control_dt, t.payload_kg) == ("task1", 6000, 0.02, 0.0)
    c = t.commands(0)
    assert c.shape == (6000, 3) and c.dtype == np.float64
    walking = c[:, 0] == 0.5
    assert walking.mean() == pytest.approx(0.5)  # 30 s walking per minute
    assert np.all(c[~walking] == 0.0) and np.all(c[:, 1:] == 0.0)
    assert np.all(c[:750, 0] == 0.5) and np.all(c[750:1500, 0] == 0.0)  # 15 s / 15 s alternation
    assert np.count_nonzero(np.diff(walking.astype(int)) == -1) == 4  # four stops
    assert c[:, 0].sum() * t.control_dt == pytest.approx(30.0)  # 30 m commanded, as Tab. XIII's Δs
    np.testing.assert_array_equal(t.commands(0), t.commands(12345))  # no randomness in task 1
    d = t.disturbances
    assert (d.kick_velocity_mps, d.push_interval_steps, d.observation_noise) == (0.12, 10, True)


def test_task2_payload_random_commands():
    t = load_task("task2")
    assert (t.episode_steps, t.payload_kg) == (15000, 2.0)
    c = t.commands(7)
    assert c.shape == (15000, 3)
    values, starts, counts = np.unique(c, axis=0, return_index=True, return_counts=True)
    assert len(values) == 16
    assert set(counts) <= {937, 938}
    for i, f in enumerate(("vx", "vy", "yaw")):
        lo, hi = COMMAND_BOUNDS[f]
        assert lo <= c[:, i].min() and c[:, i].max() <= hi
    np.testing.assert_array_equal(c, t.commands(7))  # common random numbers
    assert not np.array_equal(c, t.commands(8))


def test_task2_is_evaluated_on_16_chosen_commands_over_two_minutes():
    """Sec. IV-B / App. F: selection on 300 s of random commands, evaluation on 16 selected commands
    of varying durations, 2 minutes in all, one of them sideways to the left at 0.25 m/s (Fig. 8)."""
    assert load_task("task2").evaluation == "task2_eval"
    e = load_task("task2_eval")
    assert (e.episode_steps, e.control_dt, e.payload_kg, e.repeat) == (6000, 0.02, 2.0, False)
    assert e.duration_s == pytest.approx(120.0) and len(e.segments) == 16
    assert len({(s.vx, s.vy, s.yaw) for s in e.segments}) == 16  # 16 different commands
    assert len({s.duration_s for s in e.segments}) > 1  # of varying durations
    assert any((s.vx, s.vy, s.yaw) == (0.0, 0.25, 0.0) for s in e.segments)  # left, 0.25 m/s
    c = e.commands(0)
    np.testing.assert_array_equal(c, e.commands(99))  # the same sequence for every seed
    for i, f in enumerate(("vx", "vy", "yaw")):
        lo, hi = COMMAND_BOUNDS[f]
        assert lo <= c[:, i].min() and c[:, i].max() <= hi
    # every planar direction is asked for: forward, back, left, right
    assert c[:, 0].max() > 0 and c[:, 0].min() < 0 and c[:, 1].max() > 0 and c[:, 1].min() < 0
    assert e.evaluation is None and e.digest() != load_task("task2").digest()
    # the route d1n walked on the robot (Tab. XV: 24.02 m), 0.20 m/s on average: the reconstruction's
    # one fitted quantity is a distance the thesis states, not a CoT
    route = float(np.hypot(c[:, 0], c[:, 1]).sum() * e.control_dt)
    assert route == pytest.approx(24.0, abs=0.1)
    assert {abs(s.yaw) for s in e.segments} == {0.0, 0.5}


def test_tasks_measure_the_route_and_the_sampled_energy_and_evaluate_unpushed():
    for name in ("task1", "task2", "task2_eval"):
        t = load_task(name)
        assert (t.measure.distance, t.measure.energy) == ("floor", "sampled")
        assert t.disturbances.kick_velocity_mps == pytest.approx(0.12) and not t.disturbances.in_evaluation


@pytest.mark.parametrize("table, line, allowed", [
    ("[measure]", 'energy = "average"', "'sampled', 'integral'"),
    ("[measure]", 'distance = "odometry"', "'floor', 'path'"),
])
def test_an_unknown_accounting_or_distance_mode_is_refused_with_the_allowed_values(tmp_path, table, line, allowed):
    path = tmp_path / "mine.toml"
    path.write_text(VALID + f"\n{table}\n{line}\n")
    with pytest.raises(TaskError) as err:
        load_task(path)
    key = line.split(" ")[0]
    assert f"measure.{key}" in str(err.value) and allowed in str(err.value) and "line" in str(err.value)


def test_in_evaluation_must_be_a_flag(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(VALID + "\n[disturbances]\nin_evaluation = 1\n")
    with pytest.raises(TaskError, match=r"disturbances.in_evaluation.*true or false"):
        load_task(path)


def test_evaluation_must_name_a_task(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('evaluation = "no_such_task"\n' + VALID)
    with pytest.raises(TaskError, match=r"evaluation.*neither a built-in task"):
        load_task(path)
    (tmp_path / "other.toml").write_text(VALID.replace('"mine"', '"other"'))
    path.write_text('evaluation = "other.toml"\n' + VALID)
    assert load_task(path).evaluation == str(tmp_path / "other.toml")  # relative to the task file


def test_custom_file_and_digest(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(VALID)
    t = load_task(path)
    assert t.source == str(path)
    c = t.commands(0)
    assert c.shape == (100, 3)
    np.testing.assert_array_equal(c[0], [0.3, 0.0, 0.0])
    np.testing.assert_array_equal(c[-1], [0.0, 0.2, 0.5])
    assert (
        parse_task(VALID.replace('name = "mine"', 'name = "mine"\ndescription = "x"')).digest() == t.digest()
    )
    assert parse_task(VALID.replace("penalty = 500.0", "penalty = 600.0")).digest() != t.digest()


def test_negative_seed_refused():
    with pytest.raises(TaskError, match="seed"):
        load_task("task2").commands(-1)


def _refusal(tmp_path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(TaskError) as info:
        load_task(path)
    message = str(info.value)
    assert str(path) in message
    return message


def test_syntax_error_names_file_and_line(tmp_path):
    message = _refusal(tmp_path, VALID.replace("penalty = 500.0", "penalty = = 500.0"))
    assert "malformed TOML" in message and "line 4" in message


@pytest.mark.parametrize(
    "old, new, field, line, words",
    [
        ("episode_steps = 100", "episode_step = 100", "episode_step", 2, "unknown key"),
        ("episode_steps = 100", 'episode_steps = "100"', "episode_steps", 2, "integer"),
        ("episode_steps = 100", "episode_steps = 100.0", "episode_steps", 2, "integer"),
        ("episode_steps = 100", "episode_steps = 0", "episode_steps", 2, ">= 1"),
        ("episode_steps = 100", "episode_steps = -5", "episode_steps", 2, ">= 1"),
        ("penalty = 500.0", "penalty = -1.0", "penalty", 4, "out of range"),
        ("vx = 0.3", "vx = 0.7", "commands.segments[0].vx", 11, "-0.6 to 0.6"),
        ("vy = 0.2", "vy = true", "commands.segments[1].vy", 18, "number"),
        (
            "duration_s = 1.0\nvx = 0.3",
            "duration_s = -1.0\nvx = 0.3",
            "commands.segments[0].duration_s",
            10,
            "> 0",
        ),
        (
            "duration_s = 1.0\nvx = 0.3",
            "duration_s = 1.01\nvx = 0.3",
            "commands.segments[0].duration_s",
            10,
            "multiple of control_dt",
        ),
        ("duration_s = 1.0\nvx = 0.0", "duration_s = 1.5\nvx = 0.0", "commands.segments", 9, "add up to"),
        ("repeat = false", "repeat = 1", "commands.repeat", 7, "true or false"),
        ("yaw = 0.5", "yaw = 0.5\nspeed = 1", "commands.segments[1].speed", 20, "unknown key"),
    ],
)
def test_schema_errors_name_field_and_line(tmp_path, old, new, field, line, words):
    assert old in VALID
    message = _refusal(tmp_path, VALID.replace(old, new))
    assert f"line {line}: {field}:" in message
    assert words in message


def test_missing_key_and_both_schedules(tmp_path):
    assert "penalty: missing required key" in _refusal(tmp_path, VALID.replace("penalty = 500.0\n", ""))
    both = VALID + "\n[commands.random_commands]\ncount = 3\n"
    assert "exactly one of" in _refusal(tmp_path, both)


def test_random_bounds_checked(tmp_path):
    text = textwrap.dedent(
        """\
        name = "r"
        episode_steps = 100
        control_dt = 0.02
        penalty = 1.0
        [commands.random_commands]
        count = 4
        bounds = { vx = [0.5, 0.1] }
        """
    )
    message = _refusal(tmp_path, text)
    assert "line 7: commands.random_commands.bounds.vx: low 0.5 is above high 0.1" in message
    message = _refusal(tmp_path, text.replace("[0.5, 0.1]", "[-0.9, 0.1]"))
    assert "-0.6 to 0.6" in message
    message = _refusal(tmp_path, text.replace("count = 4", "count = 101"))
    assert "commands.random_commands.count" in message and "1 to 100" in message


def test_unknown_task_and_missing_file(tmp_path):
    with pytest.raises(TaskError, match="unknown task 'task9'.*task1, task2"):
        load_task("task9")
    with pytest.raises(TaskError, match="cannot read task file"):
        load_task(tmp_path / "nope.toml")
