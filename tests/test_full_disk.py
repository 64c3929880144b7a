"""A run folder on a file system that fills up (a real tmpfs, mounted by the test: it needs
root, as CI runs): one line naming the path and what failed, exit 1, nothing half-written
left, and the result kept where it fits: the run folder without its traces, else the
temporary folder, said where."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tests.cli_main import ringmpc_in_process as ringmpc

SMALL = ["--sats", "12", "--deorbit-ids", "3", "--steps", "40", "--viewer", "none"]


def mount_tmpfs(point: Path, size_bytes: int) -> Path:
    """A tmpfs of ``size_bytes`` mounted at the new folder ``point`` (skips without root)."""
    point.mkdir(parents=True)
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_bytes}", "tmpfs",
                           str(point)], capture_output=True, text=True)  # fmt: skip
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    return point


@pytest.fixture
def tiny_disk(tmp_path):
    """Mount a tmpfs of the size asked for (bytes) under tmp_path; unmounted at the end."""
    mounted = []

    def mount(size_bytes: int) -> Path:
        mounted.append(mount_tmpfs(tmp_path / f"disk{len(mounted)}", size_bytes))
        return mounted[-1]

    yield mount
    for point in mounted:
        subprocess.run(["umount", str(point)], check=True)


def _left_over(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*.tmp"))


@pytest.mark.swarm  # mount and umount are processes
def test_traces_that_do_not_fit_leave_the_result_and_one_line(tiny_disk):
    out = tiny_disk(32 * 1024) / "run"
    proc = ringmpc("run", *SMALL, "--out", str(out))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line == (f"ringmpc run: error: cannot write {out}/traces.csv: No space left on device "
                    f"({out}/result.json written without it)")  # fmt: skip
    result = json.loads((out / "result.json").read_text())
    assert result["traces_csv"] == "not written: No space left on device"
    assert result["position_error_km"]["mean"] > 0 and not (out / "traces.csv").exists()
    assert _left_over(out) == [] and "Traceback" not in proc.stderr


@pytest.mark.swarm
def test_a_result_that_does_not_fit_goes_to_the_temporary_folder_said_where(tiny_disk):
    out = tiny_disk(4096) / "run"
    proc = ringmpc("run", *SMALL, "--out", str(out))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert f"cannot write {out}" in line and "No space left on device" in line
    rescued = Path(line.split("the result went to ", 1)[1].rstrip(")"))
    try:
        assert rescued.parent.parent == Path(tempfile.gettempdir())
        result = json.loads(rescued.read_text())
        assert result["satellites"] == 12 and "traces_csv" in result
    finally:
        rescued.unlink()
        rescued.parent.rmdir()
    assert "Traceback" not in proc.stderr


@pytest.mark.swarm
def test_a_swarm_whose_folder_fills_up_stops_every_child_and_says_so(tiny_disk):
    from tests.test_swarm import processes_with

    out = tiny_disk(64 * 1024) / "swarm"
    proc = subprocess.run([sys.executable, "-m", "ringmpc", "swarm", *SMALL, "--out", str(out)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "No space left on device" in proc.stderr and "Traceback" not in proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert "traces_csv" in result and _left_over(out) == []
    assert processes_with(str(out)) == []  # nothing of the run left running


@pytest.mark.swarm  # the sweep's pool starts worker processes
def test_a_sweep_whose_folder_fills_up_says_so_and_resumes_once_there_is_room(tiny_disk):
    """A sweep on a 120 KB file system: one line, exit 1, no traceback, no worker left; each
    run folder it finished is whole; with room again (the tmpfs grown) the same command
    finishes the sweep, running again only what was not done."""
    from tests.result_check import valid_result
    from tests.test_swarm import processes_with

    disk = tiny_disk(120 * 1024)
    out = disk / "sweep"
    flags = ["sweep", "--scenarios", "2", "--neighbors", "2,4", "--controllers",
             "fd-mpc,centmpc", "--sats", "8", "--deorbit", "1", "--steps", "24",
             "--jobs", "2", "--out", str(out)]  # fmt: skip
    first = subprocess.run([sys.executable, "-m", "ringmpc", *flags], capture_output=True,
                           text=True, timeout=300)  # fmt: skip
    said = [ln for ln in first.stderr.splitlines() if ln.startswith("ringmpc sweep: error:")]
    assert first.returncode == 1 and len(said) == 1, first.stderr
    assert "No space left on device" in said[0] and "Traceback" not in first.stderr
    assert processes_with(str(out)) == []
    whole = [d for d in (out / "runs").iterdir() if (d / "result.json").exists()]
    for run in whole:
        valid_result(run)
    assert _left_over(out) == []
    rescued = said[0].rsplit("the result went to ", 1)[-1].rstrip(")")
    if rescued.endswith("result.json"):
        Path(rescued).unlink()
        Path(rescued).parent.rmdir()
    subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
    again = subprocess.run([sys.executable, "-m", "ringmpc", *flags], capture_output=True,
                           text=True, timeout=300)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert f"8 runs ({len(whole)} already complete" in again.stdout, again.stdout
    assert all(valid_result(d) for d in (out / "runs").iterdir())
