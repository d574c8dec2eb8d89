"""The thesis's hardware tables as the test of the simulation (codesign.hardware_tables)."""

import pytest

from codesign import hardware_tables as ht


def test_the_tables_are_the_thesis_numbers():
    # Tab. XIII / XV averages; CoT = E / Δs to the tables' rounding; E_mech = E − 0.54 Wh (App. E)
    for task in ("task1", "task2"):
        for d, r in ht.HARDWARE[task].items():
            assert r.cot == pytest.approx(r.energy_wh * 3600 / r.distance_m, rel=0.02), (task, d)
            assert r.energy_mech_wh == pytest.approx(r.energy_wh - 0.54, abs=0.011), (task, d)
    assert ht.change_pct(ht.HARDWARE_TASK1, "d1star") == pytest.approx(-18.6, abs=0.05)  # the abstract's
    assert ht.change_pct(ht.HARDWARE_TASK2, "d2star") == pytest.approx(-35.7, abs=0.05)
    assert ht.order(ht.HARDWARE_TASK1) == ("d1star", "d2star", "d2n", "d1n")
    assert ht.order(ht.HARDWARE_TASK2) == ("d2star", "d1star", "d2n", "d1n")


def test_judging_the_thesis_own_simulation_shows_what_it_missed():
    t1 = ht.judge("task1", ht.THESIS_SIM_TASK1)
    assert t1["designs"]["d1star"]["change_pct"] == pytest.approx(-12.0, abs=0.05)
    assert t1["designs"]["d1star"]["change_error_points"] == pytest.approx(6.6, abs=0.1)
    assert not t1["met"]["change"] and not t1["met"]["order"] and t1["met"]["energy"]
    assert t1["designs"]["d1n"]["distance_pct"] == pytest.approx(100 * (32.75 / 30.02 - 1))
    t2 = ht.judge("task2", ht.THESIS_SIM_TASK2)
    assert t2["met"]["order"] and not t2["met"]["distance"]


def test_the_hardware_judged_against_itself_meets_every_goal():
    for task in ("task1", "task2"):
        assert all(ht.judge(task, ht.HARDWARE[task])["met"].values())
