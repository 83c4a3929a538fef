"""``dt = "auto"``: the step that follows the impactor's speed (numerics version 3).

The rule (pedopt.sim.simulate.auto_step): a whole division of the sample interval, at
most 50 um of impactor travel and 5e-5 s a step. Read from the settings file's text as
a user writes it; the accuracy it buys is held by tests/test_accuracy.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from pedopt.optimise.settings import load_settings
from pedopt.sim.rig import load_rig_spec
from pedopt.sim.simulate import (
    AUTO_MAX_STEP_S,
    AUTO_TRAVEL_PER_STEP_M,
    auto_step,
    max_ram_speed,
)
from pedopt.study import load_study


@pytest.mark.parametrize(
    ("speed", "steps"),
    [(0.01, 2), (1.0, 2), (1.5, 3), (5.0, 10), (6.0, 12), (11.1, 23)],
)
def test_the_step_divides_the_interval_and_keeps_to_both_bounds(speed, steps):
    dt = auto_step(speed, 1e-4)
    assert dt == pytest.approx(1e-4 / steps, rel=1e-12)
    assert dt <= AUTO_MAX_STEP_S * (1 + 1e-12)
    assert speed * dt <= AUTO_TRAVEL_PER_STEP_M * (1 + 1e-9)
    # the next larger division would break a bound (the step is the largest allowed)
    if steps > 2:
        assert speed * 1e-4 / (steps - 1) > AUTO_TRAVEL_PER_STEP_M


def test_random_speeds_and_intervals_keep_to_the_bounds():
    rng = np.random.default_rng(3)
    for speed, interval in zip(
        rng.uniform(0.001, 20, 200), rng.uniform(1e-5, 1e-3, 200), strict=True
    ):
        dt = auto_step(speed, interval)
        n = interval / dt
        assert abs(n - round(n)) < 1e-9
        assert dt <= AUTO_MAX_STEP_S * (1 + 1e-12)
        assert speed * dt <= AUTO_TRAVEL_PER_STEP_M * (1 + 1e-9)


@pytest.mark.parametrize(("speed", "interval"), [(0.0, 1e-4), (-1.0, 1e-4), (1.5, 0.0)])
def test_a_step_needs_a_positive_speed_and_interval(speed, interval):
    with pytest.raises(ValueError, match="positive speed and interval"):
        auto_step(speed, interval)


def test_a_displacement_table_steps_for_its_steepest_segment(tmp_path):
    from test_rig_motion_file import motion_rig  # the motion-file tests' rig writer

    table = "time_ms,displacement_mm\n0,0\n10,5\n20,45\n"
    rig = load_rig_spec(motion_rig(tmp_path, table))
    # 5 mm in 10 ms, then 40 mm in 10 ms: 4 m/s
    assert max_ram_speed(rig) == pytest.approx(4.0)
    assert max_ram_speed(rig, 1.5) == 1.5  # a given speed replaces the table


def test_the_shipped_settings_step_with_the_speed():
    """configs/optimise.toml's dt_s = "auto" gives 1e-4/3 s at the paper's 1.5 m/s, and the
    step at 0.01 and 5 m/s (validation's speeds) through the same settings."""
    settings = load_settings("default")
    assert settings.dt_s == "auto"
    study = load_study("leg")
    for name in study.configurations:
        assert study.options_from_settings(name, settings).dt == pytest.approx(1e-4 / 3)
        slow = study.options_from_settings(name, settings, ram_speed=0.01)
        assert slow.dt == pytest.approx(5e-5)
        fast = study.options_from_settings(name, settings, ram_speed=5.0)
        assert fast.dt == pytest.approx(1e-5)


def test_a_number_in_the_settings_is_the_step(tmp_path):
    text = (load_settings.__globals__["config_dir"]() / "optimise.toml").read_text()
    path = tmp_path / "optimise.toml"
    path.write_text(text.replace('dt_s = "auto"', "dt_s = 2.5e-5", 1))
    settings = load_settings("default", path)
    assert settings.dt_s == 2.5e-5
    study = load_study("leg")
    assert study.options_from_settings("leg_mid_span", settings).dt == 2.5e-5
