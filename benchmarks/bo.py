"""Benchmark: trials to reach | |t|/t~ - 1 | <= 1 % per sampler and mode, and sampler cost.

For every configuration (``GPSampler`` in penalty and constraint mode, ``TPESampler``,
``RandomSampler``) and seed, one study of :func:`qdlib.bo.run_study` runs until a trial is
within the tolerance (early stop) or ``--max-trials`` is spent. Reported: how many seeds reached
the target, the median and spread (min-max) of the trials needed (censored runs count as
``> max``), and the sampler's own time per trial (the ``sample_time_s`` user attribute: the
suggest calls, where Optuna fits and optimises its model) binned by trial number.

Objective. Until the physics lands, a synthetic stand-in for the model design's two-dot
window: ``X = (B0, P0, B1, P1, B2)`` in [-2, 2] V and the pitch ``a`` in [60, 160] nm (6D, as
the paper). The "SVM" accepts plungers above both neighbouring barriers, decision value
``min(P0 - B0, P0 - B1, P1 - B1, P1 - B2)``: 13 % of the box. The hopping is log-linear in the
barrier, plunger and pitch, with a detuning term,
``log10(t / meV) = 0.5 + 1.2 (B1 - (P0 + P1)/2) + 0.2 (B0 + B2) - (a - 100)/30 - 0.2 (P0 - P1)^2``,
spanning nine decades over the accepted box (median 5e-3 meV), so that, as in the paper,
``t << t~`` in most of the space; target ``t~ = 0.8 meV``. A uniform draw hits 1 % with
probability 1.2e-4.

Hook for the real objective: ``--objective package.module:factory``; ``factory()`` returns a
:class:`Problem` (or any object with ``evaluate``, ``space`` and ``t_target_meV``), e.g. one that
wraps the SVM, the unit potentials and :func:`qdlib.hubbard.hubbard_parameters` into a
:data:`qdlib.bo.Evaluator`. The factory is called once in every worker process.

Run: ``.venv/bin/python benchmarks/bo.py [--seeds 5] [--max-trials 100] [--workers 2]
[--configs gp-penalty,gp-constraint,tpe-penalty,random] [--tolerance 0.01]
[--objective module:factory]``. The default run takes a few minutes on 2 cores.
"""

from __future__ import annotations

import os

# A fixed thread count per process (GPSampler repeats its trials only at a fixed count); set
# before NumPy and PyTorch load.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib  # noqa: E402
import itertools  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import optuna  # noqa: E402

from qdlib import bo  # noqa: E402

CONFIGS: dict[str, tuple[str, str]] = {
    "gp-penalty": ("gp", "penalty"),
    "gp-constraint": ("gp", "constraint"),
    "tpe-penalty": ("tpe", "penalty"),
    "tpe-constraint": ("tpe", "constraint"),
    "random": ("random", "penalty"),
}
DEFAULT_CONFIGS = "gp-penalty,gp-constraint,tpe-penalty,random"
GATES = ("B0", "P0", "B1", "P1", "B2")
# Trial counts where the sampler time is reported (docs/design.md section 10 quotes 200, 500,
# 850; the paper ran 1000 and 1900).
TIME_EDGES = (10, 25, 50, 100, 200, 500, 850, 1000, 1900)


@dataclass(frozen=True)
class Problem:
    """An objective to benchmark: the physics, its search space and the target."""

    evaluate: bo.Evaluator
    space: bo.SearchSpace
    t_target_meV: float


def synthetic_problem() -> Problem:
    """The 6D synthetic two-dot window of the module docstring."""

    def evaluate(voltages_V: np.ndarray, pitch_nm: float) -> bo.Evaluation:
        B0, P0, B1, P1, B2 = voltages_V
        decision = min(P0 - B0, P0 - B1, P1 - B1, P1 - B2)
        if decision <= 0:
            return bo.Evaluation(False, decision)
        log_t = (0.5 + 1.2 * (B1 - (P0 + P1) / 2) + 0.2 * (B0 + B2) - (pitch_nm - 100) / 30
                 - 0.2 * (P0 - P1) ** 2)
        return bo.Evaluation(True, decision, t_meV=10**log_t)

    space = bo.SearchSpace.box(GATES, voltage_bounds_V=(-2.0, 2.0), pitch_bounds_nm=(60, 160))
    return Problem(evaluate, space, 0.8)


def load_problem(spec: str | None) -> Problem:
    """``None``: the synthetic problem; ``"module:factory"``: ``factory()``."""
    if spec is None:
        return synthetic_problem()
    module, _, name = spec.partition(":")
    if not name:
        raise ValueError(f"--objective must be 'module:factory', got {spec!r}")
    return getattr(importlib.import_module(module), name)()


def run_one(spec: str | None, config: str, seed: int, max_trials: int,
            tolerance: float) -> dict:
    """One study; returns its trials-to-target (None if not reached) and sampler times."""
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    problem = load_problem(spec)
    sampler, mode = CONFIGS[config]
    start = time.perf_counter()
    study = bo.run_study(
        problem.evaluate, space=problem.space, n_trials=max_trials,
        t_target_meV=problem.t_target_meV, seed=seed, mode=mode, sampler=sampler,
        tolerance=tolerance, study_name=f"{config}-{seed}",
    )
    summary = bo.study_summary(study)
    return {
        "config": config,
        "seed": seed,
        "trials_to_target": summary["trials_to_target"],
        "accepted_fraction": summary["accepted_fraction"],
        "sample_time_s": bo.trial_table(study).sample_time_s,
        "wall_s": time.perf_counter() - start,
    }


def time_bins(max_trials: int) -> list[tuple[int, int]]:
    """Trial-number ranges ``(first, last)``, 1-based, up to ``max_trials``."""
    edges = [0, *(e for e in TIME_EDGES if e < max_trials), max_trials]
    return [(lo + 1, hi) for lo, hi in itertools.pairwise(edges)]


def report(results: list[dict], configs: list[str], max_trials: int, tolerance: float) -> None:
    print(f"\ntrials to | |t|/t~ - 1 | <= {tolerance:g} (max {max_trials} trials a study)")
    print(f"{'config':15s} {'reached':>8s} {'median':>8s} {'min-max':>11s} {'accepted':>9s}"
          f" {'wall s':>7s}   trials of each seed")
    for config in configs:
        rows = sorted((r for r in results if r["config"] == config), key=lambda r: r["seed"])
        n = [r["trials_to_target"] for r in rows]
        censored = np.array([max_trials + 1 if k is None else k for k in n], dtype=float)

        def shown(x: float) -> str:
            return f">{max_trials}" if x > max_trials else f"{x:g}"

        med, spread = shown(np.median(censored)), f"{shown(censored.min())}-{shown(censored.max())}"
        acc = np.mean([r["accepted_fraction"] for r in rows])
        wall = np.mean([r["wall_s"] for r in rows])
        seeds = " ".join("-" if k is None else str(k) for k in n)
        print(f"{config:15s} {sum(k is not None for k in n):>4d}/{len(n):<3d} {med:>8s}"
              f" {spread:>11s} {acc:>9.2f} {wall:>7.1f}   {seeds}")
    bins = time_bins(max_trials)
    print("\nsampler time per trial (s), median over the seeds' trials in each range")
    print(f"{'config':15s} " + " ".join(f"{f'{a}-{b}':>10s}" for a, b in bins))
    for config in configs:
        times = [r["sample_time_s"] for r in results if r["config"] == config]
        cells = []
        for a, b in bins:
            pooled = np.concatenate([t[a - 1 : b] for t in times])
            cells.append(f"{np.median(pooled):10.3f}" if pooled.size else f"{'':>10s}")
        print(f"{config:15s} " + " ".join(cells))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--max-trials", type=int, default=100)
    parser.add_argument("--tolerance", type=float, default=0.01)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--configs", default=DEFAULT_CONFIGS,
                        help=f"comma-separated, of {', '.join(CONFIGS)}")
    parser.add_argument("--objective", default=None, help="module:factory (default synthetic)")
    args = parser.parse_args()
    configs = args.configs.split(",")
    unknown = sorted(set(configs) - set(CONFIGS))
    if unknown:
        parser.error(f"unknown configs {unknown}; choose from {list(CONFIGS)}")
    jobs = [(args.objective, c, s, args.max_trials, args.tolerance)
            for c in configs for s in range(args.seeds)]
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(run_one, *zip(*jobs, strict=True)))
    report(results, configs, args.max_trials, args.tolerance)
    print(f"\ntotal {time.perf_counter() - start:.0f} s with {args.workers} worker(s)")


if __name__ == "__main__":
    main()
