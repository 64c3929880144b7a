"""`ringmpc ...` called in this process: ``main(argv)`` with stdout and stderr captured, the
exit status argparse raises caught. Same contract as the real process, without its start-up;
tests/test_cli.py keeps one real-process check of the entry point."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

from ringmpc.orchestrator.cli.main import main


def ringmpc_in_process(*args: str, cwd: Path | None = None, env: dict | None = None):
    out, err = io.StringIO(), io.StringIO()
    saved_env = dict(os.environ)
    try:
        if env is not None:
            os.environ.clear()
            os.environ.update(env)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            with contextlib.chdir(cwd or Path.cwd()):
                try:
                    code = int(main(list(args)))
                except SystemExit as exc:  # argparse: usage errors and --help
                    code = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 1
    finally:
        os.environ.clear()
        os.environ.update(saved_env)
    return subprocess.CompletedProcess(["ringmpc", *args], code, out.getvalue(), err.getvalue())


def ringmpc_process(*args: str, cwd: Path | None = None, env: dict | None = None, timeout=180):
    """The real entry point as a child process (for what only a process shows)."""
    return subprocess.run(
        [sys.executable, "-m", "ringmpc.orchestrator", *args],
        capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env,
    )  # fmt: skip
