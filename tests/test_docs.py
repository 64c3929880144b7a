"""The documentation: the site builds with warnings as errors, its references cover every
option and field, the tutorial's blocks run as written, and the README stays short."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ringmpc.orchestrator.cli.docs import DocsError, build_site, find_config
from ringmpc.orchestrator.cli.main import build_parser
from ringmpc.orchestrator.cli.reference import cli_reference, plugin_flags
from ringmpc.orchestrator.scenario.checks import DECLARED
from tests.cli_main import ringmpc_in_process
from tests.test_swarm import kill_all, processes_with

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def subparsers(parser, prefix="ringmpc"):
    for action in parser._actions:
        if hasattr(action, "choices") and isinstance(action.choices, dict):
            for name, sub in action.choices.items():
                yield f"{prefix} {name}", sub
                yield from subparsers(sub, f"{prefix} {name}")


@pytest.mark.swarm  # mkdocstrings' griffe asks git for each package's top level: a process
def test_the_site_builds_with_warnings_as_errors_and_has_every_page(tmp_path):
    built = build_site(find_config(), tmp_path / "site")
    pages = {p.relative_to(built["site"]).as_posix() for p in built["site"].rglob("*.html")}
    assert {f"{p.stem}.html" for p in DOCS.glob("*.md")} <= pages
    assert "index.html" in pages and built["bytes"] > 100_000, built
    home = (built["site"] / "index.html").read_text()
    assert 'href="TUTORIAL.html"' in home and "viewer.png" in home
    # the Python API page is generated from the docstrings themselves
    import ringmpc.api

    api = (built["site"] / "API_REFERENCE.html").read_text()
    first_line = ringmpc.api.run.__doc__.split("\n")[0].split("(")[0].strip()
    assert first_line and first_line in api, first_line
    assert (built["site"] / "result.schema.json").exists()  # RESULTS.md links it


def test_a_broken_link_fails_the_build_naming_it(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# x\n\n[gone](NOPE.md)\n")
    config = tmp_path / "mkdocs.yml"
    config.write_text("site_name: x\nnav:\n  - index.md\n")
    with pytest.raises(DocsError, match="Aborted with 1 warnings in strict mode"):
        build_site(config, tmp_path / "site")


def test_the_cli_reference_page_is_the_generated_one():
    assert (DOCS / "CLI.md").read_text() == cli_reference(build_parser()), (
        "run: ringmpc docs --cli-reference > docs/CLI.md"
    )


def test_every_command_and_option_is_in_the_cli_reference():
    page = (DOCS / "CLI.md").read_text()
    skip = plugin_flags()
    for name, sub in subparsers(build_parser()):
        assert f"## `{name}`" in page, name
        for action in sub._actions:
            for flag in set(action.option_strings) - skip - {"-h", "--help"}:
                assert f"`{flag}`" in page, (name, flag)


def test_every_scenario_field_is_in_the_scenario_reference():
    page = (DOCS / "SCENARIO.md").read_text()
    for d in DECLARED:
        assert f"`{d.name}`" in page or f"`{d.dotted}`" in page, d.dotted


def test_every_command_answers_help():
    for name, _ in subparsers(build_parser()):
        proc = ringmpc_in_process(*name.split()[1:], "--help")
        assert proc.returncode == 0 and "usage:" in proc.stdout, (name, proc.stderr[-300:])


def test_the_readme_is_short_and_keeps_its_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 120
    for marker in ("<!-- main-command -->", "<!-- test-command -->"):
        assert readme.count(marker) == 1, marker


def tutorial_blocks() -> list[tuple[str, str]]:
    text = (DOCS / "TUTORIAL.md").read_text()
    blocks = re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.S | re.M)
    assert blocks and all(lang in ("sh", "python") for lang, _ in blocks), blocks
    return blocks


@pytest.mark.swarm
def test_the_tutorial_runs_as_written(tmp_path):
    """Every block of docs/TUTORIAL.md, in order, in a fresh folder: the shell ones with this
    venv's ringmpc on the PATH, the Python ones with this interpreter."""
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    try:
        for lang, code in tutorial_blocks():
            cmd = (
                ["bash", "-euo", "pipefail", "-c", code]
                if lang == "sh"
                else [sys.executable, "-c", code]
            )
            proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                                  timeout=600)  # fmt: skip
            assert proc.returncode == 0, (code, proc.stdout[-2000:], proc.stderr[-2000:])
    finally:
        kill_all(processes_with(str(tmp_path)))
    assert (tmp_path / "runs/swarm/recording.rrd").stat().st_size > 0
    assert "Table 2" in (tmp_path / "runs/sweep/report/tables.md").read_text()
