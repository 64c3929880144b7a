"""`ringmpc docs`: the documentation site (mkdocs.yml, the pages in docs/) built into site/
with MkDocs, warnings as errors: a broken link, a missing page or a bad anchor fails the
build. In this process (mkdocs' Python API), so the tests build it as the command does."""

from __future__ import annotations

import logging
from pathlib import Path

CONFIG = "mkdocs.yml"


class DocsError(Exception):
    """The site cannot be built: one line, for the command line."""


def find_config(start: Path | None = None) -> Path:
    """mkdocs.yml of the repository: beside the installed package (an editable install, a
    clone) or in the working folder."""
    here = Path(__file__).resolve()
    for folder in (start or Path.cwd(), *here.parents):
        if (folder / CONFIG).is_file() and (folder / "docs").is_dir():
            return folder / CONFIG
    raise DocsError(f"no {CONFIG} here or above the package: the site builds from a clone")


def build_site(config: Path, out: Path | None = None) -> dict:
    """Build the site into ``out`` (default: site/ beside the config); its pages and bytes."""
    try:
        from mkdocs.commands.build import build
        from mkdocs.config import load_config
        from mkdocs.exceptions import Abort, ConfigurationError
    except ImportError:
        raise DocsError(
            "MkDocs is not installed: pip install -c requirements.lock -e '.[docs]'"
        ) from None
    site = (out or config.parent / "site").resolve()
    log = logging.getLogger("mkdocs")
    shown = logging.StreamHandler()  # each warning on a line of its own, then the failure
    shown.setFormatter(logging.Formatter("ringmpc docs: %(levelname)s: %(message)s"))
    log.addHandler(shown)
    log.setLevel(logging.WARNING)  # its warnings, not its chatter
    try:
        build(load_config(config_file=str(config), site_dir=str(site), strict=True))
    except (Abort, ConfigurationError) as exc:
        raise DocsError(f"{config}: {exc}") from None
    finally:
        log.removeHandler(shown)
    pages = sum(1 for _ in site.rglob("*.html"))
    size = sum(f.stat().st_size for f in site.rglob("*") if f.is_file())
    return {"site": site, "pages": pages, "bytes": size}
