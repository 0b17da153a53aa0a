"""The memory estimate of a Poisson job against the measured peak of a solve."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from qdlib.config import PROJECT_ROOT, load
from qdlib.electrostatics.memory import (
    BASE_MB,
    design_job_mb,
    memory_warnings,
    poisson_job_mb,
    solve_mb,
)
from qdlib.layouts.design import build_design

# One batched solve of k gates of the model design, in a fresh process: its peak RSS (MB),
# VmHWM (getrusage's ru_maxrss keeps the parent's peak across exec: a big pytest worker's).
PEAK = """
import sys
import numpy as np
from qdlib.config import load
from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.layouts.design import build_design
from qdlib.layouts.heterostructure import Heterostructure

spacing, k = float(sys.argv[1]), int(sys.argv[2])
cfg = load()
design = build_design(cfg["designs"]["model"], {**cfg["grid"], "spacing_nm": spacing})
stack = Heterostructure.from_config(cfg["heterostructure"]).grid(5.0)
PoissonProblem(design, stack).solve_many(np.eye(5)[:k], rtol=1e-8, max_iter=200, threads=1)
n = design.grid.shape[0] * design.grid.shape[1] * stack.nz
hwm_kb = next(int(line.split()[1]) for line in open("/proc/self/status")
              if line.startswith("VmHWM:"))
print(n, hwm_kb * 1.024e-3)
"""


@pytest.mark.parametrize("k", [1, 5])
def test_the_estimate_bounds_a_measured_solve_from_above_within_a_third(k):
    run = subprocess.run([sys.executable, "-c", PEAK, "5.0", str(k)], capture_output=True,
                         text=True, timeout=600, check=True)
    n, peak_mb = (float(v) for v in run.stdout.split())
    estimate = solve_mb(int(n), k)
    assert peak_mb <= estimate <= 1.33 * peak_mb, (n, peak_mb, estimate)


def test_the_estimate_grows_with_the_nodes_and_the_gates_solved_together():
    one = solve_mb(1_000_000, 5) - BASE_MB
    assert solve_mb(4_000_000, 5) - BASE_MB == pytest.approx(4 * one)
    assert solve_mb(10**6, 8) > solve_mb(10**6, 5) > solve_mb(10**6, 1) == solve_mb(10**6, 3)
    # past the batch only the kept fields grow
    assert solve_mb(10**6, 16) - solve_mb(10**6, 8) == pytest.approx(8 * 8.0)


def test_a_job_is_its_largest_solve():
    config = load()
    design = build_design(config["designs"]["model"], config["grid"], refine=2)
    plain = {**config["poisson"], "richardson": False}
    patch = {**config["poisson"], "richardson": True, "richardson_margin_nm": 80.0}
    whole = {**config["poisson"], "richardson": True, "richardson_margin_nm": None}
    ny, nx = design.grid.shape
    assert poisson_job_mb(design, 101, plain) == solve_mb(ny * nx * 101, 5)
    # the model's patch at h/2 is smaller than the box at h; the whole box at h/2 is 4x it
    assert poisson_job_mb(design, 101, patch) == poisson_job_mb(design, 101, plain)
    assert poisson_job_mb(design, 101, whole) == solve_mb(4 * ny * nx * 101, 5)


def test_a_grid_too_large_for_the_machine_is_named_by_validate(tmp_path, capsys):
    from qdlib.cli import main

    huge = {"grid": {"spacing_nm": 1.0, "size_nm": [2000.0, 2000.0]},
            "designs": {"model": {"kind": "model"}}, "chains": {},
            "bo": {"studies": {"model": {"design": "model", "t_target_meV": 0.8}}}}
    path = tmp_path / "huge.yaml"
    path.write_text(yaml.safe_dump(huge))
    config = load(path)
    assert design_job_mb(config, "model") > 1e6  # 1.7 TB: 4001^2 x 101 nodes
    assert main(["validate", str(path)]) == 0
    err = capsys.readouterr().err
    assert err.startswith("qdlib: warning: Poisson jobs need more memory than the ")
    assert "model 1" in err and "fix: a coarser grid.spacing_nm" in err
    assert memory_warnings(load(PROJECT_ROOT / "config" / "test.yaml")) == []
