"""robot.measure: the one Δs and E of every command (docs/selection.md, "Distance and energy")."""

import math

import numpy as np
import pytest

from robot.measure import (DISTANCE_MODES, ENERGY_MODES, MeasureError, distance, figures, path_length,
                           smoothed_track)

DT = 0.02


def _walk_with_sway(speed=0.5, seconds=30.0, sway_m=0.01, gait_hz=2.0):
    t = np.arange(0.0, seconds + DT / 2, DT)
    return np.stack([speed * t, sway_m * np.sin(2 * np.pi * gait_hz * t)], axis=1)


@pytest.mark.parametrize("gait_hz", [2.0, 2.5, 3.0])
def test_floor_distance_is_the_route_not_the_sway(gait_hz):
    xy = _walk_with_sway(gait_hz=gait_hz)
    route = 15.0
    assert path_length(xy) > route * 1.01  # the raw path counts the ±1 cm sway
    assert distance(xy, DT, "floor") == pytest.approx(route, rel=2e-3)
    assert distance(xy, DT, "path") == pytest.approx(path_length(xy))


def test_floor_distance_of_a_jittering_stand_is_small():
    # standing on the spot, the torso jittering by a few millimetres at every step (pushes, stepping)
    rng = np.random.default_rng(0)
    xy = rng.normal(0.0, 0.003, size=(1500, 2))
    assert path_length(xy) > 5.0
    assert distance(xy, DT, "floor") < 0.1 * path_length(xy)


def test_a_turn_keeps_its_arc_to_within_the_stated_shrink():
    omega, speed, seconds = 0.5, 0.3, 12.0
    t = np.arange(0.0, seconds + DT / 2, DT)
    r = speed / omega
    xy = np.stack([r * np.sin(omega * t), r * (1 - np.cos(omega * t))], axis=1)
    arc = speed * seconds
    # sinc(ωT/2) at T = 0.5 s: 0.26 %, plus the held ends
    assert distance(xy, DT, "floor") == pytest.approx(arc, rel=6e-3)


def test_the_smoothed_track_starts_and_ends_where_the_robot_did():
    xy = _walk_with_sway(sway_m=0.0)
    s = smoothed_track(xy, DT)
    assert s.shape == xy.shape
    assert np.allclose(s[0], xy[0], atol=0.07) and np.allclose(s[-1], xy[-1], atol=0.07)


def test_energy_modes_pick_the_samples():
    steps = 100
    sampled = np.full(steps, 10.0)
    mean = np.full(steps, 20.0)
    xy = np.stack([np.linspace(0, 1, steps), np.zeros(steps)], axis=1)
    a = figures(power_sampled_w=sampled, power_mean_w=mean, xy=xy, dt=DT, system_power_w=16.2, energy_mode="sampled")
    b = figures(power_sampled_w=sampled, power_mean_w=mean, xy=xy, dt=DT, system_power_w=16.2, energy_mode="integral")
    assert a.energy_mech_wh * 3600 == pytest.approx(10.0 * steps * DT)
    assert b.energy_mech_wh * 3600 == pytest.approx(20.0 * steps * DT)
    assert a.energy_wh * 3600 == pytest.approx((10.0 + 16.2) * steps * DT)
    assert a.cot == pytest.approx(a.energy_wh * 3600 / a.distance_m)
    assert (a.energy_mode, b.energy_mode, a.distance_mode) == ("sampled", "integral", "floor")


def test_standing_still_has_an_infinite_cot():
    steps = 50
    xy = np.zeros((steps, 2))
    f = figures(power_sampled_w=np.ones(steps), power_mean_w=np.ones(steps), xy=xy, dt=DT, system_power_w=16.2,
                energy_mode="sampled")
    assert f.distance_m == 0.0 and math.isinf(f.cot)


@pytest.mark.parametrize("kwargs, field", [({"energy_mode": "average"}, "energy"),
                                           ({"energy_mode": "sampled", "distance_mode": "odometry"}, "distance")])
def test_unknown_modes_are_refused_with_the_allowed_values(kwargs, field):
    steps = 10
    with pytest.raises(MeasureError) as err:
        figures(power_sampled_w=np.ones(steps), power_mean_w=np.ones(steps), xy=np.zeros((steps, 2)), dt=DT,
                system_power_w=0.0, **kwargs)
    allowed = ENERGY_MODES if field == "energy" else DISTANCE_MODES
    assert field in str(err.value) and all(a in str(err.value) for a in allowed)


def test_non_finite_tracks_are_refused():
    xy = _walk_with_sway()
    xy[5, 0] = np.nan
    with pytest.raises(MeasureError, match="NaN"):
        distance(xy, DT)
