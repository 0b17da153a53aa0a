"""The workflow on a real SLURM cluster, through the shipped profile, against a local run.

tools/slurm_cluster.sh brings up a one-node cluster (Debian's slurmctld, slurmd and munge;
partition `debug`, no accounting) for the session. config/test.yaml then runs twice, each in
its own temp folder: through ``--profile workflow/profiles/slurm`` with the partition given
as ``--default-resources slurm_partition=debug``, and locally with ``--cores 2``. Both at
once: the SLURM run idles between its status checks, the local run fills the gaps.

Checked: the SLURM run ends by itself (within TIMEOUT_S, else it is stopped and the test
fails), every job went through SLURM (a job id per job in Snakemake's log, a SLURM log per
job id in .snakemake/slurm_logs, and slurmctld's own record that the job completed), and
every NetCDF output holds the same variables as the local run's, bit for bit: each job gets
the threads its rule declares in both runs (`--cores 2` locally, `--cpus-per-task` on SLURM),
so no solver tolerance is needed. Only the recorded wall times (TIMINGS) differ, and with them
the input-file digests in the BO results' provenance attribute.

Where the cluster cannot be brought up (no root, no apt-get, another cluster's config in
/etc/slurm) the test is skipped with the script's reason; under CI (CI=true) that is a
failure instead.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qdlib import io
from qdlib.config import PROJECT_ROOT

pytestmark = [pytest.mark.slurm, pytest.mark.workflow]

CLUSTER = PROJECT_ROOT / "tools" / "slurm_cluster.sh"
PROFILE = PROJECT_ROOT / "workflow" / "profiles" / "slurm"
TEST_CONFIG = PROJECT_ROOT / "config" / "test.yaml"
# The hard limit on the two runs: past it the SLURM run is stopped and the test fails. The
# whole test took 333 s on an idle 2-core machine, 552 s with both cores busy with other work.
TIMEOUT_S = 1800
# Wall-clock durations that the solvers and studies record (seconds): equal only by chance.
TIMINGS = {"solve_seconds", "fit_seconds", "sample_time", "eval_time", "wall_time"}
SUBMITTED = re.compile(r"has been submitted with SLURM jobid (\d+) \(log: (\S+)\)")


def _cannot_run(reason: str):
    if os.environ.get("CI", "").lower() in ("true", "1"):
        pytest.fail(f"the SLURM test must run under CI, but: {reason}")
    pytest.skip(reason)


def _cluster(command: str, slurm_dir: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", str(CLUSTER), command],
        env={**os.environ, "SLURM_DIR": str(slurm_dir)},
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.fixture(scope="session")
def slurm_cluster(tmp_path_factory) -> Path:
    """A running one-node cluster for the session (its folder), stopped at the end."""
    try:
        import snakemake_executor_plugin_slurm  # noqa: F401
    except ImportError:
        _cannot_run("snakemake-executor-plugin-slurm is not installed (the `slurm` extra)")
    slurm_dir = tmp_path_factory.mktemp("slurm-cluster")
    try:
        start = _cluster("start", slurm_dir)
        if start.returncode != 0:
            _cannot_run(f"no SLURM cluster: {start.stderr.strip()[-2000:]}")
        yield slurm_dir
    finally:
        stop = _cluster("stop", slurm_dir)
        assert stop.returncode == 0, stop.stderr


def _snakemake(workdir: Path, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "snakemake",
        "--snakefile", str(PROJECT_ROOT / "Snakefile"),
        "--directory", str(workdir),
        "--configfile", str(TEST_CONFIG),
        *extra,
    ]  # fmt: skip


def _same_data(local: Path, slurm: Path) -> None:
    """The same variables, dims and attributes; values bit for bit but for the timings."""
    a, b = io.load(local), io.load(slurm)
    assert dict(a.sizes) == dict(b.sizes), local
    assert set(b.variables) == set(a.variables), local
    for name in a.variables:
        x, y = a[name], b[name]
        assert x.dims == y.dims and x.dtype == y.dtype, (local, name)
        assert _same_attrs(x.attrs, y.attrs), (local, name)
        if name in TIMINGS:
            assert np.all(np.isfinite(y.values) & (y.values >= 0)), (slurm, name)
        elif x.dtype.kind in "fc":  # bit for bit, NaNs included
            assert x.values.tobytes() == y.values.tobytes(), (local, name)
        else:
            np.testing.assert_array_equal(x.values, y.values, err_msg=f"{local}: {name}")
    # provenance holds digests of the input files, which hold timings: not compared.
    assert _same_attrs(a.attrs, b.attrs, but={"provenance"}), local


def _same_attrs(a: dict, b: dict, but: set[str] = frozenset()) -> bool:
    keys = set(a) - but
    return keys == set(b) - but and all(np.array_equal(a[k], b[k]) for k in keys)


def test_workflow_on_slurm_equals_local_run(slurm_cluster, tmp_path):
    local_dir, slurm_dir = tmp_path / "local", tmp_path / "slurm"
    slurm_log = tmp_path / "slurm-run.log"
    # The profile as a user runs it, the partition given on the command line. The plugin
    # waits 40 s after a job ends before its next status check by default; 5 s here.
    slurm_cmd = _snakemake(
        slurm_dir,
        "--profile", str(PROFILE),
        "--slurm-init-seconds-before-status-checks", "5",
        "--default-resources", "slurm_partition=debug",
    )  # fmt: skip
    started = time.monotonic()
    with slurm_log.open("w") as log:
        slurm = subprocess.Popen(
            slurm_cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        local = subprocess.run(
            _snakemake(local_dir, "--cores", "2"), capture_output=True, text=True,
            timeout=TIMEOUT_S,
        )  # fmt: skip
        assert local.returncode == 0, local.stderr[-5000:]
        local_s = time.monotonic() - started
        try:
            slurm.wait(timeout=max(1.0, TIMEOUT_S - (time.monotonic() - started)))
        except subprocess.TimeoutExpired:
            pytest.fail(
                f"the SLURM run did not end by itself within {TIMEOUT_S} s:\n"
                + slurm_log.read_text()[-5000:]
            )
    finally:
        if slurm.poll() is None:  # SIGINT: Snakemake cancels its SLURM jobs, then exits
            os.killpg(slurm.pid, signal.SIGINT)
            try:
                slurm.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(slurm.pid, signal.SIGKILL)
                slurm.wait()
    print(f"local run {local_s:.0f} s, SLURM run {time.monotonic() - started:.0f} s (both at once)")
    text = slurm_log.read_text()
    assert slurm.returncode == 0, text[-5000:]
    assert "Error in rule" not in text, text[-5000:]

    # Every job went through SLURM: as many submissions as the local run had jobs (the
    # target rule `all` runs in Snakemake itself in both), each with its own SLURM log
    # and slurmctld's record that it completed.
    n_local = int(re.findall(r"(\d+) of \1 steps \(100%\) done", local.stdout + local.stderr)[-1])
    assert f"{n_local} of {n_local} steps (100%) done" in text
    submitted = SUBMITTED.findall(text)
    assert len(submitted) == n_local - 1, text[-5000:]
    assert len({jobid for jobid, _ in submitted}) == len(submitted)
    ctld_log = (slurm_cluster / "log" / "slurmctld.log").read_text()
    for jobid, job_log in submitted:
        path = Path(job_log)
        assert path.is_relative_to(slurm_dir / ".snakemake" / "slurm_logs") and path.is_file()
        assert path.name == f"{jobid}.log"
        assert "1 of 1 steps (100%) done" in path.read_text(), path
        assert f"_job_complete: JobId={jobid} WEXITSTATUS 0" in ctld_log, jobid

    # The report, on the login node, through the same profile.
    report = subprocess.run(
        _snakemake(slurm_dir, "--profile", str(PROFILE), "--report", "report.html"),
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert report.returncode == 0, report.stderr[-3000:]
    assert (slurm_dir / "report.html").stat().st_size > 50_000

    # Every NetCDF output equals the local run's.
    outputs = sorted(p.relative_to(local_dir) for p in (local_dir / "results").rglob("*.nc"))
    assert outputs, "the local run wrote no NetCDF file"
    assert outputs == sorted(
        p.relative_to(slurm_dir) for p in (slurm_dir / "results").rglob("*.nc")
    )
    for rel in outputs:
        _same_data(local_dir / rel, slurm_dir / rel)
