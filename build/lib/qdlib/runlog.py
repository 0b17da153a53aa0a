"""Logging for rule scripts and the CLI: to the rule's log file and to stderr."""

from __future__ import annotations

import logging
import sys
from pathlib import Path


def setup(log_file: str | Path | None = None, *, name: str = "qdlib") -> logging.Logger:
    """Root-level logging to ``log_file`` (created) and stderr; returns the ``name`` logger.

    Progress bars (tqdm) write to stderr, which Snakemake shows and, in rule scripts, the
    log captures through this handler's stream as well.

    An uncaught exception is logged with its traceback (``sys.excepthook``), so a failed
    rule's log file says why it failed; Python then exits non-zero as usual. An interrupt
    (Ctrl-C) is one line. Snakemake runs
    every ``script:`` in its own Python process, so the hook covers exactly one rule script.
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
    logger = logging.getLogger(name)

    def log_uncaught(exc_type, exc, tb) -> None:
        # Replaces the default hook: the stderr handler prints the same traceback.
        if issubclass(exc_type, KeyboardInterrupt):  # Ctrl-C: one line, not a traceback
            logger.error("interrupted (Ctrl-C); rerun the same command to resume")
            return
        logger.critical("failed with %s", exc_type.__name__, exc_info=(exc_type, exc, tb))

    sys.excepthook = log_uncaught
    return logger
