"""The knee's separate and coupled criteria, and restraint fracture, on hand-made paths."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from pedopt.impact import injuries
from pedopt.impact.model import JOINT_NAMES, KNEE

THETA_C, DELTA_C = np.radians(16.0), 15e-3
LINE_THETA, LINE_DELTA = np.radians(24.0), 22e-3  # a line outside the corner of the box


def _model(fracture_on: str, criterion: float = 200.0) -> SimpleNamespace:
    injury = np.full((len(JOINT_NAMES), 1), np.nan)
    injury[7] = criterion
    return SimpleNamespace(
        n=1,
        labels=("hand",),
        injury_Nm=injury,
        theta_c=THETA_C,
        delta_c=DELTA_C,
        line_theta=LINE_THETA,
        line_delta=LINE_DELTA,
        knee_fracture_on=fracture_on,
    )


def _walk(m: SimpleNamespace, theta: np.ndarray, delta: np.ndarray, moment: np.ndarray):
    """Feed a path through injuries.update sample by sample (t = sample index in ms)."""
    j = len(JOINT_NAMES)
    marks = (
        np.zeros((j, 1), bool),
        np.full((j, 1), np.nan),
        np.full((j, 1), np.nan),
        np.full((3, 1), np.nan),
        np.full((3, 1), np.nan),
    )
    for k in range(theta.size):
        phi = np.zeros((j, 1))
        phi[KNEE] = -theta[k]  # valgus is -phi at the knee
        shear = np.zeros((j, 1))
        shear[KNEE] = delta[k]
        m_el = np.zeros((j, 1))
        m_el[7] = moment[k]
        f = SimpleNamespace(phi=phi, shear=shear, m_el=m_el, m_d=np.zeros((j, 1)))
        marks = injuries.update(m, f, *marks, k * 1e-3)
    return SimpleNamespace(
        broken=marks[0], t_fracture=marks[1], x_fracture=marks[2], t_knee=marks[3], x_knee=marks[4]
    )


def _ramp(end: float, n: int = 101) -> np.ndarray:
    return np.linspace(0.0, end, n)


def test_a_path_crossing_only_the_line_fires_the_coupled_criterion_alone():
    # both to 90 % of their own limit: inside the box, but 0.9 (16/24 + 15/22) > 1
    s = _walk(_model("coupled"), _ramp(0.9 * THETA_C), _ramp(0.9 * DELTA_C), _ramp(0.0))
    assert np.isnan(s.t_knee[0, 0]) and np.isnan(s.t_knee[1, 0])
    assert np.isfinite(s.t_knee[2, 0])
    assert s.broken[KNEE, 0] and s.t_fracture[KNEE, 0] == s.t_knee[2, 0]
    # the line sum reaches 1 at the fraction x of the ramp with x*0.9*(16/24 + 15/22) = 1
    x = 1.0 / (0.9 * (16 / 24 + 15 / 22))
    assert abs(s.t_knee[2, 0] - np.ceil(x * 100) * 1e-3) < 1e-12
    assert injuries.first_knee_criterion(s, 0) == "knee coupled line"


def test_a_path_crossing_only_a_separate_limit_fires_it_and_not_the_line():
    s = _walk(_model("separate"), _ramp(1.2 * THETA_C), _ramp(0.0), _ramp(0.0))
    assert np.isfinite(s.t_knee[0, 0]) and np.isnan(s.t_knee[1, 0])
    assert np.isnan(s.t_knee[2, 0])  # 1.2 * 16/24 < 1
    assert s.t_fracture[KNEE, 0] == s.t_knee[0, 0]
    assert abs(np.degrees(s.x_knee[0, 0]) - 16.0) < 0.2
    assert injuries.first_knee_criterion(s, 0) == "knee angle theta_c"


def test_varus_and_negative_shear_count_as_their_magnitudes():
    s = _walk(_model("separate"), _ramp(0.0), _ramp(-1.2 * DELTA_C), _ramp(0.0))
    assert np.isfinite(s.t_knee[1, 0]) and s.broken[KNEE, 0]


def test_a_path_crossing_neither_fires_nothing():
    s = _walk(_model("coupled"), _ramp(0.4 * THETA_C), _ramp(0.4 * DELTA_C), _ramp(150.0))
    assert np.isnan(s.t_knee).all() and not s.broken.any()
    assert injuries.first_knee_criterion(s, 0) == "none"


def test_the_separate_mode_does_not_fracture_on_the_line_alone_but_reports_it():
    s = _walk(_model("separate"), _ramp(0.9 * THETA_C), _ramp(0.9 * DELTA_C), _ramp(0.0))
    assert np.isfinite(s.t_knee[2, 0]) and not s.broken[KNEE, 0]
    rows = injuries.events(_model("separate"), s)
    assert [r["criterion"] for r in rows] == ["knee coupled line"]


def test_a_restraint_fractures_at_the_first_sample_its_moment_reaches_the_criterion():
    m = _model("separate", criterion=200.0)
    s = _walk(m, _ramp(0.0), _ramp(0.0), np.linspace(0.0, 400.0, 101))  # 4 Nm per ms
    assert s.t_fracture[7, 0] == 50e-3 and s.x_fracture[7, 0] == 200.0
    rows = injuries.events(m, s)
    assert rows == [
        {
            "design": 0,
            "label": "hand",
            "time_ms": 50.0,
            "place": "leg_distal",
            "criterion": "restraint moment >= 200.0 Nm",
            "value": 200.0,
            "unit": "Nm",
        }
    ]
