"""Benchmark: one study run by k = 1 and k = 2 `qdlib tune` workers on a shared PostgreSQL.

For each seed, the configured study (default: the model design's, constraint mode, GP) runs
from scratch with ``k`` workers started together on one ``bo.storage`` (a PostgreSQL server,
``tools/postgres_server.sh start`` first), each a ``qdlib tune`` process on the workflow's
inputs under ``--results`` (``make run`` first). Reported per k: seeds on target, trials to
target (the first COMPLETE trial meeting every target, counted in trial order), COMPLETE
trials, and the wall time from the workers' start to the last one's end. The GP sampler treats
the other worker's RUNNING trial as a pending point, so k = 2 proposes each point with one
trial less information: it pays when the physics of a trial costs more than the sampler's
proposal and the study needs many trials.

Run: ``tools/postgres_server.sh start; .venv/bin/python benchmarks/shared_workers.py
[--config config/config.yaml] [--study model] [--mode constraint] [--seeds 0 1 2 3 4]
[--results results]``; the studies are deleted from the server before and after each run, and
the results files go to a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
import yaml

from qdlib import config as qconfig
from qdlib.cli import study_files
from qdlib.tuning.storage import open_storage

ROOT = Path(__file__).resolve().parents[1]


def _server_url() -> str:
    return subprocess.run([str(ROOT / "tools" / "postgres_server.sh"), "url"], check=True,
                          capture_output=True, text=True).stdout.strip()


def _delete(url: str, name: str) -> None:
    try:
        optuna.delete_study(study_name=name, storage=open_storage(url))
    except KeyError:
        pass


def run(args: argparse.Namespace, k: int, seed: int, url: str, work: Path) -> dict:
    name = f"{args.study}-{args.mode}-s{seed}"
    _delete(url, name)
    results = work / f"k{k}-s{seed}"
    design = qconfig.load(args.config)["bo"]["studies"][args.study]["design"]
    (results / design).mkdir(parents=True)
    for f in study_files(qconfig.load(args.config), args.study, args.results).values():
        (results / design / f.name).symlink_to(f.resolve())
    user = yaml.safe_load(Path(args.config).read_text()) or {}
    user.setdefault("bo", {})["storage"] = url
    config = work / f"k{k}-s{seed}.yaml"
    config.write_text(yaml.safe_dump(user))
    cmd = [sys.executable, "-m", "qdlib.cli", "tune", str(config), "--study", args.study,
           "--mode", args.mode, "--seed", str(seed), "--results", str(results)]
    start = time.perf_counter()
    workers = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True) for _ in range(k)]
    for w in workers:
        _, err = w.communicate()
        if w.returncode != 0:
            raise RuntimeError(f"worker failed: {err[-2000:]}")
    wall = time.perf_counter() - start
    summary = json.loads((results / design / "bo" / f"{name}.json").read_text())
    _delete(url, name)
    return {"k": k, "seed": seed, "wall_s": wall, "to_target": summary["trials_to_target"],
            "complete": summary["trials_used"], "newton": summary.get("trials_newton")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    p.add_argument("--study", default="model")
    p.add_argument("--mode", default="constraint")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--results", type=Path, default=ROOT / "results")
    args = p.parse_args()
    url = _server_url()
    work = Path(tempfile.mkdtemp(prefix="qdlib-shared-"))
    rows = []
    try:
        for seed in args.seeds:
            for k in (1, 2):
                rows.append(run(args, k, seed, url, work))
                print(rows[-1], flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    for k in (1, 2):
        mine = [r for r in rows if r["k"] == k]
        hit = [r["to_target"] for r in mine if r["to_target"] is not None]
        print(f"k={k}: {len(hit)}/{len(mine)} on target, trials to target "
              f"{sorted(hit)} (median {statistics.median(hit) if hit else None}), wall "
              f"{statistics.median(r['wall_s'] for r in mine):.0f} s median "
              f"({min(r['wall_s'] for r in mine):.0f}-{max(r['wall_s'] for r in mine):.0f})")


if __name__ == "__main__":
    main()
