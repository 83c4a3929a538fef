"""The user guide: its command reference is the parser's, its nav lists every page.

``make docs`` (run by ``make test``) builds the site strictly, which catches broken
links; these tests catch what a build cannot: a reference page that no longer says what
``--help`` says, and a page left out of (or missing from) the nav.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

from pedopt import cli
from pedopt.config import repo_root

ROOT = repo_root()


def _tool():
    spec = importlib.util.spec_from_file_location(
        "cli_reference", ROOT / "tools" / "cli_reference.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("cli_reference", module)
    spec.loader.exec_module(module)
    return module


def _nav_pages() -> list[str]:
    """The .md files named in mkdocs.yml's nav (read as text: the file needs no YAML parser)."""
    text = (ROOT / "mkdocs.yml").read_text()
    nav = text[text.index("\nnav:") :]
    return re.findall(r":\s*([\w./-]+\.md)\s*$", nav, flags=re.M)


def test_the_command_reference_is_what_the_parser_prints():
    page = ROOT / "docs" / "commands.md"
    assert page.read_text(encoding="utf-8") == _tool().reference(), (
        "docs/commands.md is out of date: run python tools/cli_reference.py"
    )


def test_the_reference_holds_every_command_and_action():
    text = _tool().reference()
    for name, _ in cli.COMMANDS:
        assert f"## `pedopt {name}`" in text, name
    for words in ("model show", "corridors check", "corridors import", "corridors build"):
        assert f"## `pedopt {words}`" in text
    assert "--readme" in text.split("## `pedopt bench`")[1]  # the hidden option is listed


def test_the_reference_check_fails_on_a_stale_page(tmp_path, monkeypatch):
    tool = _tool()
    stale = tmp_path / "commands.md"
    stale.write_text(tool.reference().replace("--seed", "--sead", 1))
    monkeypatch.setattr(tool, "PAGE", stale)
    assert tool.main(["--check"]) == 1
    assert tool.main([]) == 0 and tool.main(["--check"]) == 0


def test_every_page_is_in_the_nav_and_every_nav_entry_is_a_page():
    nav = _nav_pages()
    assert "model.md" in nav and "commands.md" in nav and "notes/index.md" in nav
    pages = {str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md")}
    # docs/model.md is written separately; every other page must be in the nav, and back
    assert sorted(pages - set(nav)) == []
    assert sorted(set(nav) - pages - {"model.md"}) == []
    assert len(nav) == len(set(nav))


def test_the_readme_is_short_and_links_the_guide():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 200
    for page in _nav_pages():
        # the guide's own pages; the API page, the sources and the notes' sub-pages aside
        if "/" not in page and page not in ("api.md", "literature-facts.md", "corridor-methods.md"):
            assert f"docs/{page}" in text, page
    assert "RECONSTRUCTED" in text and "make docs" in text


def test_no_help_text_shows_a_doubled_percent():
    assert "%%" not in _tool().reference()


def test_the_injury_summary_shows_one_percent_sign():
    """The COMMANDS table is argparse's help= (%-formatted) and description= (not)."""
    text = _tool().reference()
    assert "restraint moments at 50% fracture risk" in text.split("## `pedopt model`")[0]
    injury = text.split("## `pedopt injury`")[1].split("## `pedopt uncertainty`")[0]
    assert "50%%" not in injury.split("Simulate a calibrated design")[0]


def test_the_docs_build_is_strict():
    """make docs fails on a warning; mkdocs.yml makes every link and nav problem a warning."""
    text = (ROOT / "mkdocs.yml").read_text()
    assert re.search(r"^strict: true$", text, flags=re.M)
    for key in ("omitted_files", "not_found", "unrecognized_links", "anchors"):
        assert re.search(rf"^\s+{key}: warn$", text, flags=re.M), key
    make = (ROOT / "Makefile").read_text()
    build = re.findall(r"^\t.*mkdocs build.*$", make, flags=re.M)
    assert len(build) == 1 and "--strict" in build[0]
    # --quiet drops warnings below the logger's level, so strict mode never counts them
    # (a build without docs/model.md passed with it)
    assert "--quiet" not in build[0] and " -q" not in build[0]
    assert re.search(r"^test:.*\n(\t.*\n)*\t@\$\(MAKE\) --no-print-directory docs$", make, re.M)


def test_the_docs_tools_are_in_the_installed_extras():
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'^docs = \[.*"mkdocs>=', pyproject, flags=re.M)
    assert "'.[test,dask,rating,uncertainty,docs]'" in (ROOT / "Makefile").read_text()


def test_docs_links_do_not_leave_the_docs_folder():
    """A link out of docs/ (../pedopt/x.py) works on GitHub but not in the built site."""
    for page in (ROOT / "docs").rglob("*.md"):
        for link in re.findall(r"\]\(([^)#\s]+)", page.read_text()):
            if re.match(r"[a-z]+:", link):
                continue
            target = (page.parent / link).resolve()
            assert target.is_relative_to((ROOT / "docs").resolve()), (page, link)


def test_the_tool_runs_from_a_path_outside_the_repository(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _tool().reference().startswith("# Command reference\n")
    assert not list(Path(tmp_path).iterdir())
