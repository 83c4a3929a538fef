"""What the figures say, read from their matplotlib objects (titles, texts, legends, ticks).

Pixels are not compared: each test names the piece of text or the tick a reader relies on
and checks it is there (and, for crowding, that no two tick labels overlap once drawn).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from pedopt import cli, plotting
from pedopt.sim.simulate import simulate
from pedopt.study import load_study


@pytest.fixture(scope="module")
def leg():
    """The shipped leg study and the Table 4 design simulated in every configuration."""
    study = load_study("leg")
    chars = study.space.decode(study.space.table4())
    sims = {n: simulate(study.rigs[n], chars, study.sim_options(n)) for n in study.configurations}
    return study, sims


def all_texts(fig) -> list[str]:
    """Every string drawn on ``fig``: figure texts, titles, axis texts and legends."""
    out = [t.get_text() for t in fig.texts]
    if fig._suptitle is not None:
        out.append(fig._suptitle.get_text())
    legends = list(fig.legends)
    for ax in fig.axes:
        out += [ax.get_title(), *(t.get_text() for t in ax.texts)]
        if ax.get_legend() is not None:
            legends.append(ax.get_legend())
    for legend in legends:
        out += [t.get_text() for t in legend.get_texts()]
    return out


def labelled_ticks(axis, lo: float, hi: float) -> list[float]:
    """Tick values with a non-empty label inside ``[lo, hi]`` (the figure drawn first)."""
    values = axis.get_majorticklocs()
    labels = [t.get_text() for t in axis.get_majorticklabels()]
    return [v for v, t in zip(values, labels, strict=True) if t and lo <= v <= hi]


def overlapping_labels(fig, axis) -> list[tuple[str, str]]:
    """Pairs of visible tick labels of ``axis``, major and minor, whose boxes overlap."""
    renderer = fig.canvas.get_renderer()
    lo, hi = sorted(axis.get_view_interval())
    pairs = [
        *zip(axis.get_majorticklabels(), axis.get_majorticklocs(), strict=True),
        *zip(axis.get_minorticklabels(), axis.get_minorticklocs(), strict=True),
    ]
    boxes = [
        (t.get_text(), t.get_window_extent(renderer))
        for t, v in pairs
        if t.get_text() and lo <= v <= hi
    ]
    return [
        (a, b) for i, (a, ba) in enumerate(boxes) for b, bb in boxes[i + 1 :] if ba.overlaps(bb)
    ]


def draw(fig):
    FigureCanvasAgg(fig).draw()
    return fig


# ------------------------------------------------------------------ ticks


@pytest.mark.parametrize(
    ("lo", "hi"),
    [(0.291, 0.3115), (0.0795, 0.097), (0.08, 1.0), (1e-5, 30.0), (2.0, 2.001)],
)
@pytest.mark.parametrize("at_least", [2, 3])
def test_log_ticks_put_the_values_asked_for_inside_any_range(lo, hi, at_least):
    ticks = plotting.log_ticks(lo, hi, at_least=at_least)
    assert len(ticks) >= at_least and len(set(ticks)) == len(ticks)
    assert all(lo <= t <= hi for t in ticks)
    assert len(ticks) <= plotting.MAX_LOG_TICKS


def test_log_ticks_prefer_the_one_two_five_progression():
    assert plotting.log_ticks(0.08, 1.0, at_least=3) == pytest.approx([0.1, 0.2, 0.5, 1.0])
    assert plotting.log_ticks(0.04, 0.12) == pytest.approx([0.05, 0.1])


# ------------------------------------------------------------------ pareto


def _cloud_and_front():
    """200 designs over two decades and a front squeezed into [0.081, 0.095] x [0.29, 0.32]."""
    rng = np.random.default_rng(3)
    f1 = 10 ** rng.uniform(-1, 0.5, 200)
    f2 = 10 ** rng.uniform(-0.5, 1, 200)
    front = pd.DataFrame(
        {"eval": [200, 201, 202, 203], "f1": [0.081, 0.085, 0.09, 0.095]}
        | {"f2": [0.32, 0.31, 0.30, 0.29]}
    )
    evals = pd.DataFrame({"eval": np.arange(200), "f1": f1, "f2": f2})
    return pd.concat([evals, front], ignore_index=True), front


def test_pareto_has_labelled_ticks_inside_the_front():
    evals, front = _cloud_and_front()
    fig = draw(
        plotting.plot_pareto(
            evals, front, 1, n_doe=50, penalty=1e3, rule="asf", title="leg", banner=""
        )
    )
    ax_all, ax_front = fig.axes
    # the whole cloud's log axes hold no labelled tick within the narrow front: the
    # reason the zoom exists
    assert labelled_ticks(ax_all.xaxis, 0.081, 0.095) == []
    assert len(labelled_ticks(ax_front.xaxis, 0.081, 0.095)) >= 2
    assert len(labelled_ticks(ax_front.yaxis, 0.29, 0.32)) >= 2
    for ax in (ax_all, ax_front):
        assert overlapping_labels(fig, ax.xaxis) == [] and overlapping_labels(fig, ax.yaxis) == []
    legend = [t.get_text() for t in ax_all.get_legend().get_texts()]
    assert legend == ["DOE designs", "NSGA-II", "Pareto front", "selected (asf)"]
    assert "4 designs" in ax_front.get_title()


def test_a_front_over_decades_is_zoomed_on_log_axes_with_ticks_inside():
    front = pd.DataFrame(
        {"eval": [0, 1, 2, 3], "f1": [0.01, 0.03, 0.1, 0.5], "f2": [2.0, 0.2, 0.01, 0.001]}
    )
    fig = draw(plotting.plot_pareto(front, front, 2, n_doe=0, penalty=1e3, rule="knee", title="t"))
    ax_front = fig.axes[1]
    assert ax_front.get_xscale() == ax_front.get_yscale() == "log"
    assert len(labelled_ticks(ax_front.xaxis, 0.01, 0.5)) >= 2
    assert len(labelled_ticks(ax_front.yaxis, 0.001, 2.0)) >= 2
    assert overlapping_labels(fig, ax_front.xaxis) == []
    assert overlapping_labels(fig, ax_front.yaxis) == []


# ------------------------------------------------------------------ convergence


@pytest.mark.parametrize("evaluations", [24_000, 120_000])
@pytest.mark.parametrize(("f1_first", "f1_last"), [(0.12, 0.04), (0.33, 0.2), (0.3, 5e-4)])
def test_convergence_ticks_do_not_crowd_on_a_long_run(evaluations, f1_first, f1_last):
    # six-digit evaluation counts overlapped at matplotlib's default tick density
    n = np.linspace(40, evaluations, 60).astype(int)
    history = pd.DataFrame(
        {
            "evaluations": n,
            "best_f1": np.geomspace(f1_first, f1_last, len(n)),
            "best_f2": np.geomspace(0.31, 0.2901, len(n)),
            "hypervolume": 1 - 1 / np.sqrt(n),
        }
    )
    fig = draw(plotting.plot_convergence(history, title="leg: convergence"))
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            assert overlapping_labels(fig, axis) == [], ax.get_ylabel()
        assert 2 <= len(labelled_ticks(ax.xaxis, *ax.get_xlim())) <= 6
        assert len(labelled_ticks(ax.yaxis, *sorted(ax.get_ylim()))) >= 2, ax.get_ylabel()
    assert fig.axes[0].get_yscale() == "log"


# ------------------------------------------------------------------ fits


def _metrics(study):
    return {
        name: {"nrms": 0.081 + 0.01 * k, "inside": 0.33, "iso18571": 0.78}
        | {"iso18571_grade": "fair"}
        for k, name in enumerate(study.configurations)
    }


def test_fits_panels_carry_their_metrics_and_the_design_id(leg):
    study, sims = leg
    metrics = _metrics(study)
    metrics["leg_distal_third"] |= {"iso18571": None, "iso18571_grade": ""}
    fig = plotting.plot_fits(
        list(study.corridors.values()), sims, cfc=180.0, metrics=metrics, design=58
    )
    titles = {ax.get_title().split("\n")[0]: ax.get_title() for ax in fig.axes}
    for k, name in enumerate(study.configurations):
        nrms = f"NRMS {100 * (0.081 + 0.01 * k):.1f} %"
        assert nrms in titles[name] and "in band 33 %" in titles[name]
    assert "ISO 18571 0.78 (fair)" in titles["leg_mid_span"]
    assert "ISO 18571 not rated" in titles["leg_distal_third"]
    texts = all_texts(fig)
    assert "Fits of the selected design (eval 58)" in texts
    assert any("eval 58" in t and "CFC 180" in t for t in texts)  # the legend line


def test_fits_say_reconstructed_once_per_figure(leg):
    study, sims = leg
    corridors = list(study.corridors.values())
    assert {c.provenance for c in corridors} == {"reconstructed"}
    fig = plotting.plot_fits(corridors, sims, cfc=180.0, metrics=_metrics(study), design=1)
    said = [t for t in all_texts(fig) if "reconstructed" in t.lower()]
    assert said == [plotting.RECONSTRUCTED_PLOT_LABEL]


# ------------------------------------------------------------------ other figures


def test_corridors_figure_has_a_legend(leg):
    study, _ = leg
    fig = plotting.plot_corridors(study.corridors)
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [
        "corridor band",
        "corridor average",
        "bottoming out (dotted line)",
    ]


def _validation_frame(evals: list[int], selected: int) -> pd.DataFrame:
    rows = [
        {
            "eval": e,
            "selected": e == selected,
            "configuration": "leg_mid_span",
            "peak_ratio": 1.5,
            "stiffness_ratio": 2.0,
            "target_ratio": 1.69,
        }
        for e in evals
    ]
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    ("evals", "title"),
    [
        ([7], "ratios (the selected design)"),
        ([9], "ratios (design 9)"),
        ([7, 9, 11], "ratios (3 designs validated)"),
    ],
)
def test_validation_title_says_which_designs_were_validated(leg, evals, title):
    study, _ = leg
    d = np.linspace(0, 0.04, 50)
    curves = {"leg_mid_span": {"dynamic": (d, 1e4 * d), "quasi-static": (d, 6e3 * d)}}
    fig = plotting.plot_validation(
        _validation_frame(evals, 7), curves, [study.corridors["leg_mid_span"]]
    )
    assert fig.axes[-1].get_title() == title
    assert "every design" not in " ".join(all_texts(fig))


def test_injury_intervals_explain_bars_markers_and_colours():
    sources = ["seeds", "combined"]
    rows = []
    for config in ("leg_mid_span", "leg_distal_third"):
        for s in sources:
            rows.append(
                {"configuration": config, "source": s, "restraint": "mid"}
                | {"min_Nm": 80, "q05_Nm": 90, "q50_Nm": 100, "q95_Nm": 110, "max_Nm": 120}
                | {"selected_Nm": 101, "paper_Nm": 344}
            )
    fig = plotting.plot_injury_intervals(pd.DataFrame(rows), ["leg_mid_span"])
    legend = [t.get_text() for t in fig.axes[-1].get_legend().get_texts()]
    for key in ("bar: 5-95 %", "thin line: its range", "dot: its median", "red: every source"):
        assert any(t.startswith(key) for t in legend), key
    assert "selected design" in legend and "paper (Kerrigan et al.)" in legend


def test_sobol_legend_explains_bars_and_whiskers():
    names = ["a", "b"]
    rows = [
        {"region": "near", "output": "f1", "parameter": p}
        | {"S1": 0.2, "S1_low": 0.1, "S1_high": 0.3, "ST": 0.4, "ST_low": 0.3, "ST_high": 0.5}
        | {"method": "saltelli", "n_base": 64, "q2": math.nan, "confidence": 0.9}
        for p in names
    ]
    fig = plotting.plot_sobol(pd.DataFrame(rows), names)
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == [
        "bar: ST, total index",
        "bar: S1, first-order index",
        "whisker: 90% bootstrap interval",
    ]


# ------------------------------------------------------------------ simulate --speed


def test_a_speed_other_than_the_corridors_is_named(leg):
    study, sims = leg
    corridor = study.corridors["leg_mid_span"]
    assert corridor.ram_speed_m_s == 1.5
    note = "corridor at 1.5 m/s (test speed), simulated at 0.5 m/s"
    fig = plotting.plot_moment_deflection(sims["leg_mid_span"], corridor, speed_m_s=0.5)
    assert note in fig.axes[0].get_title()
    for speed in (None, 1.5):
        fig = plotting.plot_moment_deflection(sims["leg_mid_span"], corridor, speed_m_s=speed)
        assert "simulated at" not in fig.axes[0].get_title()


def test_simulate_cli_prints_the_speed_note(tmp_path, capsys):
    args = ["simulate", "leg", "--location", "mid_span", "--plot", str(tmp_path / "a.png")]
    assert cli.main([*args, "--speed", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "note: the plot's corridor at 1.5 m/s (test speed), simulated at 0.5 m/s" in out
    assert cli.main(args) == 0
    assert "note:" not in capsys.readouterr().out


def test_parameter_spread_legend_says_what_dots_and_boxes_are():
    rng = np.random.default_rng(1)
    groups = {"near-optimal set": rng.uniform(0, 1, (40, 3)), "seeds": rng.uniform(0, 1, (4, 3))}
    fig = plotting.plot_parameter_spread(
        ["a", "b", "c"], groups, np.full(3, 0.5), truth=np.full(3, 0.4)
    )
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert sorted(legend) == sorted(
        ["near-optimal set: dots, each design; box, 5-95 %", "seeds", "selected design", "truth"]
    )
