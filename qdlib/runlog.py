"""Logging for rule scripts and the CLI: to the rule's log file and to stderr."""

from __future__ import annotations

import logging
import sys
from pathlib import Path


def setup(log_file: str | Path | None = None, *, name: str = "qdlib") -> logging.Logger:
    """Root-level logging to ``log_file`` (created) and stderr; returns the ``name`` logger.

    Progress bars (tqdm) write to stderr, which Snakemake shows and, in rule scripts, the
    log captures through this handler's stream as well.
    """
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        handlers.append(logging.FileHandler(log_file, mode="w"))
    logging.basicConfig(
        level=logging.INFO,
        handlers=handlers,
        force=True,
        format="%(asctime)s %(name)s %(levelname)s: %(message)s",
    )
    return logging.getLogger(name)
