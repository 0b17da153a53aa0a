"""runlog.setup: a rule script's uncaught exception lands, with its traceback, in its log."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def run_script(tmp_path, body: str) -> tuple[subprocess.CompletedProcess, str]:
    script = tmp_path / "script.py"
    log_file = tmp_path / "logs" / "rule.log"
    script.write_text(
        textwrap.dedent(
            f"""
            from qdlib import runlog

            log = runlog.setup({str(log_file)!r})
            log.info("started")
            """
        )
        + textwrap.dedent(body)
    )
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    return run, log_file.read_text()


def test_uncaught_exception_is_logged_with_traceback_and_fails(tmp_path):
    run, log = run_script(
        tmp_path,
        """
        def solve():
            raise ValueError("boom")

        solve()
        """,
    )
    assert run.returncode != 0
    assert "started" in log
    assert "Traceback (most recent call last)" in log
    assert "in solve" in log  # the full traceback, not just the message
    assert "ValueError: boom" in log
    assert "ValueError: boom" in run.stderr  # still shown on the console, once
    assert run.stderr.count("Traceback") == 1


def test_successful_script_logs_no_failure(tmp_path):
    run, log = run_script(tmp_path, "log.info('done')\n")
    assert run.returncode == 0, run.stderr
    assert "done" in log and "CRITICAL" not in log


def test_an_interrupt_is_one_line_not_a_traceback(tmp_path):
    run, log = run_script(tmp_path, "raise KeyboardInterrupt\n")
    assert run.returncode != 0
    assert "interrupted (Ctrl-C); rerun the same command to resume" in log
    assert "Traceback" not in log + run.stderr
