"""`ringmpc report`: Tables 2-4 against statistics computed independently from runs.csv."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import statistics
import struct
from pathlib import Path

import numpy as np
import pytest

from ringmpc.orchestrator.cli.sweep import main as cli_main
from ringmpc.orchestrator.experiments.report import (
    angular_difference_deg,
    input_per_satellite,
    write_report,
)
from ringmpc.orchestrator.experiments.sweep import SweepParams, run_sweep
from ringmpc.orchestrator.scenario import scenario_from_dict

PARAMS = SweepParams(
    scenarios=2, neighbors=(2, 4), controllers=("centmpc", "fd-mpc", "dmpc-is"),
    satellites=9, deorbit=2, steps=6, seed=4,  # two different gap patterns: {5, 8}, {5, 7}
)  # fmt: skip
LABELS = ["CentMPC", "FD-MPC", "DMPC-IS"]
KINDS = ["centmpc", "fd-mpc", "dmpc-is"]
FIGURES = (
    "fig1_angular_difference.png",
    "fig2_total_input.png",
    "fig3_error_and_input_vs_neighbors.png",
)


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    run_sweep(PARAMS, out, jobs=2)
    return out


@pytest.fixture(scope="module")
def written(sweep_dir) -> list[Path]:
    return write_report(sweep_dir)


def runs_csv(sweep_dir: Path) -> list[dict]:
    with open(sweep_dir / "runs.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def markdown_tables(text: str) -> dict[str, list[list[str]]]:
    """Section title -> table rows (cells stripped), header first, separator dropped."""
    tables, title = {}, None
    for line in text.splitlines():
        if line.startswith("## "):
            title = line[3:].split(":")[0]
            tables[title] = []
        elif line.startswith("|") and not line.startswith("|---"):
            cells = re.split(r"(?<!\\)\|", line.strip().strip("|"))
            tables[title].append([c.strip() for c in cells])
    return tables


def expected_cell(rows: list[dict], column: str, p: int, kind: str) -> tuple[float, float]:
    values = [
        float(r[column]) for r in rows if int(r["neighbors"]) == p and r["controller"] == kind
    ]
    return statistics.mean(values), statistics.stdev(values)


def parse_cell(cell: str) -> tuple[float, float]:
    match = re.fullmatch(r"μ = (\S+), σ = (\S+)", cell)
    assert match, cell
    return float(match[1]), float(match[2])


def shown_as(value: float) -> object:
    """What a printed value must match: 3 decimals, or 3 significant digits below 0.01."""
    return pytest.approx(value, abs=5e-4) if abs(value) >= 0.01 else pytest.approx(value, rel=6e-3)


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.swarm
@pytest.mark.parametrize(
    ("table", "column"),
    [("Table 2", "position_error_mean_km"), ("Table 3", "total_input")],
)
def test_tables_give_mean_and_sample_std_over_scenarios_per_cell(sweep_dir, written, table, column):
    tables = markdown_tables((sweep_dir / "report" / "tables.md").read_text())
    rows = runs_csv(sweep_dir)
    assert len(rows) == 2 * 2 * 3
    header, *body = tables[table]
    assert header == ["\\|N\\|", *LABELS]
    assert [r[0] for r in body] == ["2", "4"]
    for line in body:
        p = int(line[0])
        for cell, kind in zip(line[1:], KINDS, strict=True):
            mean, std = expected_cell(rows, column, p, kind)
            assert parse_cell(cell) == (shown_as(mean), shown_as(std))


@pytest.mark.swarm
def test_table_4_is_the_mean_optimization_time_per_run_of_each_controller(sweep_dir, written):
    header, *body = markdown_tables((sweep_dir / "report" / "tables.md").read_text())["Table 4"]
    assert header[0] == "Controller" and [r[0] for r in body] == LABELS
    rows = runs_csv(sweep_dir)
    for line, kind in zip(body, KINDS, strict=True):
        mine = [float(r["optimization_time_s"]) for r in rows if r["controller"] == kind]
        assert line[1] == f"{statistics.mean(mine):.2f}" and line[4] == str(len(mine))
        assert line[3] == "-", "the paper's controllers do not iterate"


@pytest.mark.swarm
def test_report_json_sets_each_cell_beside_the_papers(sweep_dir, written):
    report = json.loads((sweep_dir / "report" / "report.json").read_text())
    rows = runs_csv(sweep_dir)
    assert len(report["cells"]) == 2 * 5 * 3, "every cell of the paper's Tables 2-3"
    assert report["compared"] == 2 * 2 * 3, "the sweep has p = 2, 4 only"
    cell = next(
        c for c in report["cells"]
        if (c["table"], c["neighbors"], c["controller"]) == (3, 4, "fd-mpc")
    )  # fmt: skip
    mu, sigma = expected_cell(rows, "total_input", 4, "fd-mpc")
    assert cell["ours"]["mu"] == pytest.approx(mu) and cell["ours"]["sigma"] == pytest.approx(sigma)
    assert cell["paper"] == {"mu": 2.076, "sigma": 0.300}, "Table 3 of the paper, p = 4"
    assert cell["within_1_sigma"] == (abs(mu - 2.076) <= 0.300)
    assert cell["normalized_error"] == pytest.approx(abs(mu - 2.076) / 0.300)
    flags = [c["within_1_sigma"] for c in report["cells"] if c["ours"] is not None]
    assert report["within_1_sigma"] == sum(flags)
    missing = [c for c in report["cells"] if c["neighbors"] == 8]
    assert all(c["ours"] is None and c["within_1_sigma"] is None for c in missing)


@pytest.mark.swarm
def test_the_report_draws_three_real_png_figures(sweep_dir, written):
    assert [p.name for p in written] == ["tables.md", "report.json", *FIGURES]
    for name in FIGURES:
        path = sweep_dir / "report" / name
        width, height = png_size(path)
        assert width >= 400 and height >= 300
        assert 10_000 < path.stat().st_size < 300_000


@pytest.mark.swarm
def test_a_partial_sweep_shows_missing_cells_as_dashes(sweep_dir, tmp_path):
    partial = tmp_path / "partial"
    shutil.copytree(sweep_dir, partial, ignore=shutil.ignore_patterns("report"))
    (partial / "runs.csv").unlink()  # killed before the end: rebuilt from the folders
    for folder in (partial / "runs").iterdir():
        if folder.name.startswith("dmpc-is") or folder.name.startswith("fd-mpc-p4"):
            (folder / "result.json").unlink()
    write_report(partial)
    tables = markdown_tables((partial / "report" / "tables.md").read_text())
    _, p2, p4 = tables["Table 2"]
    assert p2[3] == "-" and p4[2] == "-" and p4[3] == "-"
    assert p2[1].startswith("μ = ") and p2[2].startswith("μ = ")
    assert tables["Table 4"][3] == ["DMPC-IS", "-", "-", "-", "0"]
    for name in FIGURES:
        assert png_size(partial / "report" / name)[0] >= 400


def test_angular_difference_wraps_across_pi_and_is_in_degrees():
    cols = {
        "sat": np.array([0, 1, 0, 1]),
        "theta_rad": np.array([3.1, 0.5, -3.1, 0.7]),
        "setpoint_theta_rad": np.array([-3.1, 0.4, 3.1, np.nan]),
    }
    diff = angular_difference_deg(cols)
    expected_0 = math.degrees(6.2 - 2 * math.pi), math.degrees(-6.2 + 2 * math.pi)
    assert diff[0] == pytest.approx(expected_0)
    assert diff[1] == pytest.approx([math.degrees(0.1)])  # the uncommanded last step is dropped


def test_input_per_satellite_sums_the_one_norm_over_steps():
    cols = {
        "sat": np.array([0, 1, 0, 1, 0, 1]),
        "a_rho_m_s2": np.array([1e-4, 0.0, -2e-4, 0.0, np.nan, np.nan]),
        "a_t_m_s2": np.array([-1e-4, 3e-4, 0.0, 0.0, np.nan, np.nan]),
        "a_z_m_s2": np.array([0.0, 0.0, 0.0, 1e-4, np.nan, np.nan]),
    }
    assert input_per_satellite(cols) == pytest.approx({0: 4e-4, 1: 4e-4})


def test_report_on_a_folder_that_is_no_sweep_exits_2_with_one_line(tmp_path, capsys):
    assert cli_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "DIR" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.swarm
def test_a_sweep_with_dmpc_coop_gets_a_fourth_column_and_panel(tmp_path):
    params = SweepParams(
        scenarios=1, neighbors=(2,), controllers=("dmpc-coop", "dmpc-is"),
        satellites=8, deorbit=2, steps=4, seed=4,
    )  # fmt: skip
    run_sweep(params, tmp_path, jobs=1)
    write_report(tmp_path)
    tables = markdown_tables((tmp_path / "report" / "tables.md").read_text())
    # the paper's three always have their column (a missing one says so), then dmpc-coop
    assert tables["Table 2"][0] == ["\\|N\\|", *LABELS, "DMPC-coop"]
    coop_cell = tables["Table 2"][1][-1]
    rows = [r for r in runs_csv(tmp_path) if r["controller"] == "dmpc-coop"]
    assert len(rows) == 1 and coop_cell.startswith(
        f"μ = {float(rows[0]['position_error_mean_km']):.3f}"
    )
    assert tables["Table 2"][1][1] == "-", "CentMPC did not run"
    # Table 4 has its exchanges per step: K = 10 every step here (no tolerance)
    coop_time = next(line for line in tables["Table 4"] if line[0] == "DMPC-coop")
    result = json.loads((tmp_path / rows[0]["run_folder"] / "result.json").read_text())
    assert result["coop"]["rounds_per_step"]["mean"] == 10.0
    assert float(rows[0]["exchanges_per_step"]) == 10.0 and coop_time[3] == "10.00"


@pytest.mark.swarm
def test_a_shell_sweep_reports_each_planes_metrics_over_scenarios(tmp_path):
    base = scenario_from_dict({
        "orbit": {"inclination_deg": 53.0},
        "ring": {"satellites": 18, "deorbit": 3},
        "shell": {"planes": 3, "phasing": 1, "failures": "shell"},  # planes differ
    }).to_dict()  # fmt: skip
    params = SweepParams(
        scenarios=2, neighbors=(2,), controllers=("centmpc", "dmpc-is"),
        satellites=18, deorbit=3, steps=5, seed=7, base=base,
    )  # fmt: skip
    run_sweep(params, tmp_path, jobs=2)
    write_report(tmp_path)
    text = (tmp_path / "report" / "tables.md").read_text()
    assert "## Per plane: Walker shell 53: 18/3/1" in text
    tables = per_plane_tables(text)
    results = {
        (r["controller"], int(r["scenario"])): json.loads(
            (tmp_path / r["run_folder"] / "result.json").read_text()
        )["shell"]["per_plane_metrics"]
        for r in runs_csv(tmp_path)
    }
    report = json.loads((tmp_path / "report" / "report.json").read_text())["shell"]
    assert report["walker"] == "53: 18/3/1" and len(report["cells"]) == 2 * 3
    columns = {"CentMPC": "centmpc", "DMPC-IS": "dmpc-is"}
    for title, key in [("position error", None), ("total input", "total_input"),
                       ("delta-v", "delta_v_m_s")]:  # fmt: skip
        table = next(t for name, t in tables.items() if name.startswith(title))
        assert [row[0] for row in table[1:]] == ["0", "1", "2"]
        for label, kind in columns.items():
            col = table[0].index(label)
            for plane in range(3):
                values = [
                    results[(kind, j)][plane]["position_error_km"]["mean"]
                    if key is None
                    else results[(kind, j)][plane][key]
                    for j in range(2)
                ]
                mean, std = parse_cell(table[1 + plane][col])
                assert mean == pytest.approx(statistics.mean(values), rel=2e-3, abs=1e-3)
                assert std == pytest.approx(statistics.stdev(values), rel=2e-3, abs=1e-3)
                cell = next(c for c in report["cells"]
                            if (c["controller"], c["plane"]) == (kind, plane))  # fmt: skip
                metric = cell["position_error_mean_km" if key is None else key]
                assert metric["mean"] == pytest.approx(statistics.mean(values), rel=1e-12)
                assert metric["n"] == 2


def per_plane_tables(text: str) -> dict[str, list[list[str]]]:
    """The per-plane tables of |N| = 2, by their titles' metric ("position error at ...")."""
    tables, title = {}, None
    for line in text.splitlines():
        if line.startswith("### "):
            title = line.split(", ", 1)[1]
            tables[title] = []
        elif line.startswith("## "):
            title = None
        elif title and line.startswith("|") and not line.startswith("|---"):
            tables[title].append([c.strip() for c in line.strip().strip("|").split("|")])
    return tables
