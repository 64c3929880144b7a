"""Progress bars for long work (on stderr, only when it is a terminal)."""

from __future__ import annotations

import contextlib

from tqdm import tqdm


@contextlib.contextmanager
def step_progress(total: int, label: str):
    """Yields a callable to call once per finished step."""
    bar = tqdm(total=total, desc=label, unit="step", disable=None, leave=False)
    try:
        yield lambda _k: bar.update(1)
    finally:
        bar.close()
