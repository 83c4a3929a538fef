"""Every column of a run's tables has a unit and a meaning in columns.csv."""

from __future__ import annotations

import pandas as pd
from conftest import make_quick_run


def test_every_pareto_column_is_documented(tmp_path):
    run = make_quick_run(tmp_path, "thigh")
    front = pd.read_csv(run / "pareto.csv")
    docs = pd.read_csv(run / "columns.csv", keep_default_na=False).set_index("column")
    assert list(docs.index) == list(front.columns)
    assert (docs["unit"] != "").all() and (docs["meaning"] != "").all(), docs
    assert docs.loc["f1", "unit"] == docs.loc["f2", "unit"] == "dimensionless"
    assert docs.loc["thigh_mid_span_rms_Nm", "unit"].startswith("Nm")
    assert docs.loc["prox_angle_1", "unit"] == "rad"
    evals = pd.read_csv(run / "evaluations.csv", nrows=1)
    assert set(evals.columns) <= set(docs.index)
