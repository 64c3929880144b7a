"""The fast lane (`pytest -m "not swarm"`) starts no process: tests/conftest.py makes every way
of starting one fail a test not marked `swarm`, naming the test and the call."""

from __future__ import annotations

import multiprocessing
import multiprocessing.util
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.conftest import _STARTERS, FORK_CHILD_EXIT, ProcessStarted, processes_forbidden

ROOT = Path(__file__).resolve().parents[1]
WHO = "tests/planted.py::test_x (call)"
FORK = os.fork  # taken before any guard patches it, as `from os import fork` would be


def _nothing() -> None:  # a picklable target
    pass


STARTS = {
    "subprocess.run": (lambda: subprocess.run(["true"], check=True), "subprocess.Popen(true)"),
    "check_output": (lambda: subprocess.check_output(["true"]), "subprocess.Popen(true)"),
    "os.popen": (lambda: os.popen("true").close(), "subprocess.Popen"),
    "os.system": (lambda: os.system("true"), "os.system('true')"),
    "os.fork": (lambda: os.fork(), "os.fork()"),  # looked up when called, as code does
    "os.spawnv": (lambda: os.spawnv(os.P_WAIT, "/bin/true", ["true"]), "os.fork()"),
    "os.posix_spawn": (
        lambda: os.posix_spawn("/bin/true", ["true"], dict(os.environ)),
        "os.posix_spawn(true)",
    ),
    "fork Process": (
        lambda: multiprocessing.get_context("fork").Process(target=_nothing).start(),
        "multiprocessing Process.start(",
    ),
    "forkserver": (
        lambda: multiprocessing.get_context("forkserver").Process(target=_nothing).start(),
        "multiprocessing Process.start(",
    ),
    "multiprocessing.util.spawnv_passfds": (  # what starts the forkserver itself
        lambda: multiprocessing.util.spawnv_passfds("/bin/true", ["true"], ()),
        "_posixsubprocess.fork_exec(true)",
    ),
}


@pytest.mark.parametrize("start", STARTS, ids=list(STARTS))
def test_every_way_to_start_a_process_is_refused_naming_the_test_and_the_call(start):
    call, shown = STARTS[start]
    with processes_forbidden(WHO) as caught:
        with pytest.raises(ProcessStarted) as refused:
            call()
    message = str(refused.value)
    assert message.startswith(f"{WHO} is not marked swarm but started a process: {shown}")
    assert "@pytest.mark.swarm" in message
    assert caught == [message], "recorded too, for a test that swallows the error"


def test_the_refusal_is_no_exception_the_code_under_test_catches():
    with processes_forbidden(WHO), pytest.raises(ProcessStarted):
        try:
            subprocess.run(["true"])
        except Exception:  # what a library's error handling would catch
            pytest.fail("ProcessStarted was caught as an Exception")


def test_leaving_the_guard_puts_back_what_was_there():
    before = [getattr(owner, attribute) for owner, attribute, *_ in _STARTERS]
    with processes_forbidden(WHO):
        during = [getattr(owner, attribute) for owner, attribute, *_ in _STARTERS]
    assert all(a is not b for a, b in zip(before, during, strict=True))
    assert [getattr(owner, attribute) for owner, attribute, *_ in _STARTERS] == before


@pytest.mark.swarm  # this one does fork: the guard cannot refuse such a fork, only record it
def test_a_fork_past_the_patches_is_recorded_and_its_child_ends_at_once():
    with processes_forbidden(WHO) as caught:
        pid = FORK()  # in the child, the guard's at-fork hook exits at once
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == FORK_CHILD_EXIT
    assert len(caught) == 1 and caught[0].startswith(f"{WHO} is not marked swarm but forked")


PLANTED = """
import multiprocessing
import multiprocessing.util
import os
import subprocess
import threading

import pytest


def test_unmarked_runs_a_command():
    subprocess.run(["true"], check=True)


def test_unmarked_starts_a_pool_process():
    multiprocessing.get_context("spawn").Process(target=print).start()


def test_unmarked_whose_thread_swallows_the_refusal():
    thread = threading.Thread(target=lambda: os.system("true"))
    thread.start()
    thread.join()


@pytest.fixture(scope="module")
def forked():
    os.fork()


def test_unmarked_with_a_fixture_that_forks(forked):
    pass


def test_unmarked_without_a_process():
    assert sum(range(4)) == 6


@pytest.mark.swarm
def test_marked_runs_a_command():
    assert subprocess.run(["true"]).returncode == 0


@pytest.mark.swarm
class TestMarkedClass:
    def test_forks_a_process(self):
        process = multiprocessing.get_context("fork").Process(target=print)
        process.start()
        process.join(30)
        assert process.exitcode == 0
"""


@pytest.mark.swarm
def test_a_planted_suite_fails_exactly_its_unmarked_tests_that_start_processes(tmp_path):
    """The repository's conftest beside planted tests, in a pytest of its own (--strict-markers:
    the conftest registers `swarm` itself when no ini file does)."""
    shutil.copy(ROOT / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "pytest.ini").write_text("[pytest]\naddopts = --strict-markers\n")
    (tmp_path / "test_planted.py").write_text(textwrap.dedent(PLANTED))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "1000"}  # summary lines whole
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:randomly",
         "--rootdir", str(tmp_path), "-q", "-rfEp", "--tb=line", "-W", "ignore", str(tmp_path)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    out = proc.stdout
    assert proc.returncode == 1, out + proc.stderr
    outcomes = ("PASSED ", "FAILED ", "ERROR ")
    summary = {line.split(" - ")[0] for line in out.splitlines() if line.startswith(outcomes)}
    assert summary == {
        "FAILED test_planted.py::test_unmarked_runs_a_command",
        "FAILED test_planted.py::test_unmarked_starts_a_pool_process",
        "FAILED test_planted.py::test_unmarked_whose_thread_swallows_the_refusal",
        "ERROR test_planted.py::test_unmarked_with_a_fixture_that_forks",
        "PASSED test_planted.py::test_unmarked_without_a_process",
        "PASSED test_planted.py::test_marked_runs_a_command",
        "PASSED test_planted.py::TestMarkedClass::test_forks_a_process",
    }, out
    refused = "is not marked swarm but started a process: "
    for who, call in [
        ("test_unmarked_runs_a_command (call)", "subprocess.Popen(true)"),
        ("test_unmarked_starts_a_pool_process (call)", "multiprocessing Process.start("),
        ("test_unmarked_whose_thread_swallows_the_refusal (call)", "os.system('true')"),
        ("test_unmarked_with_a_fixture_that_forks (setup)", "os.fork()"),
    ]:
        assert f"test_planted.py::{who} {refused}{call}" in out, (who, out)
    assert "(the error was caught, and the test went on)" in out
