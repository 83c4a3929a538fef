"""The HTML report: one self-contained, well-nested file with images and the provenance warning."""

from __future__ import annotations

import base64
import dataclasses
import html
import re
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from conftest import make_quick_run

from pedopt import cli, injury, report, rundir
from pedopt.optimise.select import STIFFNESS_RATIO_LIMIT, stiffness_flags

VOID = {"meta", "img", "br", "hr", "link", "input"}


@pytest.fixture(scope="module")
def leg_run(tmp_path_factory) -> Path:
    return make_quick_run(tmp_path_factory.mktemp("report"), "leg")


class Nesting(HTMLParser):
    """Records tags; fails on a closing tag that does not match the open one."""

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.tags: list[str] = []
        self.sources: list[str] = []
        self.errors: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for key, value in attrs:
            if key in ("src", "href"):
                self.sources.append(value or "")
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
        else:
            self.stack.pop()


def test_report_is_one_self_contained_html_file(leg_run, monkeypatch, capsys):
    assert not (leg_run / "injury.csv").exists()
    assert cli.main(["report", str(leg_run)]) == 0
    path = leg_run / "report.html"
    assert f"wrote {path}" in capsys.readouterr().out
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    parser = Nesting()
    parser.feed(text)
    parser.close()
    assert parser.errors == [] and parser.stack == []
    assert {"html", "head", "body", "title", "table", "img", "h2"} <= set(parser.tags)
    # Every image is embedded; nothing is fetched from elsewhere.
    assert parser.sources and all(s.startswith("data:image/png;base64,") for s in parser.sources)
    assert len(parser.sources) >= 4  # Pareto, fits, convergence, injury
    for src in parser.sources:
        assert base64.b64decode(src.split(",", 1)[1]).startswith(b"\x89PNG\r\n\x1a\n")
    # The reconstructed corridors are flagged prominently.
    assert 'id="provenance-warning"' in text and "RECONSTRUCTED" in text
    assert text.index("provenance-warning") < text.index("<h2>Configuration</h2>")
    for section in ("Pareto front", "Fits", "Convergence", "Selected design", "Injury moments"):
        assert f"<h2>{section}" in text
    assert "Timings" in text and "NSGA-II generations" in text and "nsga2_s" not in text
    # Injury moments were computed for the report and cached in the run.
    assert (leg_run / "injury.csv").is_file()
    rows = injury.read_injury(rundir.open_run(leg_run), rundir.open_run(leg_run).selected_eval)
    assert rows is not None
    for value in rows["injury_moment_Nm"]:
        assert f"{value:.1f}" in text
    for paper in ("131", "344", "177"):
        assert re.search(rf">{paper}<", text)
    assert "prox_angle_1" in text and "skin contact" in text


def test_validate_and_injury_refresh_the_report(leg_run, capsys):
    path = leg_run / "report.html"
    assert "Not validated yet" in path.read_text(encoding="utf-8")  # rendered by the test above
    assert cli.main(["validate", str(leg_run)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"refreshed {path}"
    text = path.read_text(encoding="utf-8")
    assert "Not validated yet" not in text
    for ratio in pd.read_csv(leg_run / "validation.csv")["peak_ratio"]:
        assert f">{ratio:.2f}<" in text
    # every front member's injury moments: the report gains the other designs' table
    front = pd.read_csv(leg_run / "pareto.csv")
    assert len(front) > 1, "a one-member front cannot show the other designs"
    assert "Other designs in injury.csv" not in text
    assert cli.main(["injury", str(leg_run), "--design", "all"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"refreshed {path}"
    text = path.read_text(encoding="utf-8")
    assert f"Other designs in injury.csv ({len(front) - 1})" in text


def test_no_report_is_made_and_a_failed_refresh_says_so(leg_run, monkeypatch, capsys):
    path = leg_run / "report.html"
    kept = path.read_bytes()
    path.unlink()
    try:
        assert cli.main(["injury", str(leg_run)]) == 0
        assert "refreshed" not in capsys.readouterr().out and not path.exists()
        path.write_bytes(kept)

        def broken(run):
            raise RuntimeError("no figures today")

        monkeypatch.setattr(report, "build_report", broken)
        assert cli.main(["injury", str(leg_run)]) == 0  # the command's own outputs stand
        line = capsys.readouterr().out.splitlines()[-1]
        assert line.startswith(f"pedopt: {path} is now out of date")
        assert "no figures today" in line and f"pedopt report {leg_run}" in line
        assert path.read_bytes() == kept
    finally:
        path.write_bytes(kept)


def test_the_selected_design_is_always_in_the_front_table(leg_run, monkeypatch):
    run = rundir.open_run(leg_run)
    front = pd.read_csv(leg_run / "pareto.csv").sort_values("f1")
    assert len(front) >= 3
    worst = int(front["eval"].iloc[-1])  # last by f1: outside the inline rows below
    monkeypatch.setattr(report, "PARETO_INLINE_ROWS", 2)
    fake = dataclasses.replace(run, selected={**run.require_selected(), "eval": worst})
    inline = report._pareto(fake).split("<details>")[0]
    rows = re.findall(r"<tr( class=\"selected\")?><td class=\"text\">(\d+)</td>", inline)
    assert [int(e) for _, e in rows] == [*front["eval"].iloc[:2].astype(int), worst]
    assert [bool(c) for c, _ in rows] == [False, False, True]
    assert "and, below them, the selected design" in inline


def test_stiffness_flags_are_in_selected_json_and_the_report(leg_run):
    run = rundir.open_run(leg_run)
    sel = run.require_selected()
    assert sel["stiffness_ratio_limit"] == STIFFNESS_RATIO_LIMIT
    assert sel["flags"] == stiffness_flags(sel["characteristics"])
    text = report.build_report(run)
    assert "<h3>Stiffness flags</h3>" in text and "as listed in selected.json" in text
    for flag in sel["flags"]:
        assert html.escape(flag["message"]) in text
    if not sel["flags"]:
        assert '<p class="note">None. ' in text
    # a run written before the flags: the report works them out from the characteristics
    old = {k: v for k, v in sel.items() if k not in ("flags", "stiffness_ratio_limit")}
    planted = {
        **old["characteristics"],
        "mid_restraint": {
            **old["characteristics"]["mid_restraint"],
            "angle_rad": [0.0, 0.1, 0.2, 0.3, 0.4, 0.6],
            "moment_Nm": [0.0, 10.0, 10.0, 386.0, 500.0, 5000.0],
        },
    }
    section = report._flags(old, planted)
    assert "predates the flags" in section and 'id="stiffness-flags"' in section
    for flag in stiffness_flags(planted):
        assert html.escape(flag["message"]) in section


def test_report_out_option_and_errors(leg_run, tmp_path, monkeypatch, capsys):
    out = tmp_path / "nested" / "leg.html"
    assert report.write_report(leg_run, out) == out and out.is_file()
    with pytest.raises(ValueError, match=r"expected a file name ending in \.html"):
        report.write_report(leg_run, tmp_path / "report.pdf")
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "not a pedopt run directory" in capsys.readouterr().err


def test_no_warning_for_digitised_corridors(leg_run):
    run = rundir.open_run(leg_run)
    assert "provenance-warning" in report._warning(run)
    digitised = {
        n: dataclasses.replace(c, provenance="digitized") for n, c in run.study.corridors.items()
    }
    fake = SimpleNamespace(study=SimpleNamespace(corridors=digitised))
    assert report._warning(fake) == ""
