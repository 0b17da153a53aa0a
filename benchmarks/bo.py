"""Benchmark: trials to reach | |t|/t~ - 1 | <= 1 % per sampler and mode, and sampler cost.

For every configuration (``GPSampler`` in penalty and constraint mode, ``TPESampler``,
``RandomSampler``) and seed, one study of :func:`qdlib.tuning.engine.run_study` runs until a
trial is within the tolerance (early stop) or ``--max-trials`` is spent. Reported: how many
seeds reached the target, the median and spread (min-max) of the trials needed (censored runs
count as ``> max``), and the sampler's own time per trial (the ``sample_time_s`` user attribute: the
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

Real physics: ``--config config/config.yaml --study model`` runs the configured study
through :func:`qdlib.tuning.studies.tune_study` (SVM, superposition at the pitch, LCHO + vegas, and
the config's warm start and penalty slope) on the workflow's outputs under ``--results``
(``make run`` first), with the sampler and mode of each benchmark configuration and
``--max-trials`` as ``bo.n_trials``. ``--set bo.warm_start_fraction=1`` (dotted key, YAML
value, repeatable) changes the config for an ablation. Studies live in memory: nothing under
``results/`` is touched.

Hook for any other objective: ``--objective package.module:factory``; ``factory()`` returns a
:class:`Problem` (or any object with ``evaluate``, ``space`` and ``t_target_meV``). The factory
is called once in every worker process.

Run: ``.venv/bin/python benchmarks/bo.py [--seeds 5] [--max-trials 100] [--workers 2]
[--configs gp-penalty,gp-constraint,tpe-penalty,random] [--tolerance 0.01]
[--objective module:factory | --config FILE --study NAME [--set key=value]...]``. The default
(synthetic) run takes a few minutes on 2 cores; a real model study 15-40 s (200 trials).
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
import yaml  # noqa: E402

from qdlib import config as qconfig  # noqa: E402
from qdlib import io  # noqa: E402
from qdlib.tuning import engine, results  # noqa: E402
from qdlib.tuning.loss import Evaluation, Evaluator, Targets  # noqa: E402
from qdlib.tuning.plan import Sampling, StudyPlan  # noqa: E402
from qdlib.tuning.space import SearchSpace  # noqa: E402

CONFIGS: dict[str, tuple[str, str]] = {
    "gp-penalty": ("gp", "penalty"),
    "gp-constraint": ("gp", "constraint"),
    "tpe-penalty": ("tpe", "penalty"),
    "tpe-constraint": ("tpe", "constraint"),
    "random": ("random", "penalty"),
}
DEFAULT_CONFIGS = "gp-penalty,gp-constraint,tpe-penalty,random"
GATES = ("B0", "P0", "B1", "P1", "B2")
# Trial counts where the sampler time is reported (the paper quotes 200, 500,
# 850; the paper ran 1000 and 1900).
TIME_EDGES = (10, 25, 50, 100, 200, 500, 850, 1000, 1900)


@dataclass(frozen=True)
class Problem:
    """An objective to benchmark: the physics, its search space and the target."""

    evaluate: Evaluator
    space: SearchSpace
    t_target_meV: float


def synthetic_problem() -> Problem:
    """The 6D synthetic two-dot window of the module docstring."""

    def evaluate(voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
        B0, P0, B1, P1, B2 = voltages_V
        decision = min(P0 - B0, P0 - B1, P1 - B1, P1 - B2)
        if decision <= 0:
            return Evaluation(False, decision)
        log_t = (0.5 + 1.2 * (B1 - (P0 + P1) / 2) + 0.2 * (B0 + B2) - (pitch_nm - 100) / 30
                 - 0.2 * (P0 - P1) ** 2)
        return Evaluation(True, decision, t_meV=10**log_t)

    space = SearchSpace.box(GATES, voltage_bounds_V=(-2.0, 2.0), pitch_bounds_nm=(60, 160))
    return Problem(evaluate, space, 0.8)


def load_problem(spec: str | None) -> Problem:
    """``None``: the synthetic problem; ``"module:factory"``: ``factory()``."""
    if spec is None:
        return synthetic_problem()
    module, _, name = spec.partition(":")
    if not name:
        raise ValueError(f"--objective must be 'module:factory', got {spec!r}")
    return getattr(importlib.import_module(module), name)()


@dataclass(frozen=True)
class RealStudy:
    """A configured study on the workflow's outputs (``--config``, ``--study``, ``--set``)."""

    config_path: str
    study: str
    results: str
    overrides: tuple[str, ...] = ()

    def config(self, sampler: str, max_trials: int, tolerance: float) -> dict:
        cfg = io.read_yaml(self.config_path) or {}
        for item in self.overrides:
            key, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"--set takes key=value, got {item!r}")
            *parents, leaf = key.split(".")
            node = cfg
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = yaml.safe_load(value)
        cfg = qconfig.validate(cfg)
        cfg["bo"]["n_trials"] = max_trials
        cfg["bo"]["studies"][self.study]["n_trials"] = max_trials
        cfg["bo"]["tolerance"] = tolerance
        cfg["bo"]["storage"] = None
        cfg["bo"]["studies"][self.study]["sampler"] = sampler
        return cfg


def run_real(real: RealStudy, sampler: str, mode: str, seed: int, max_trials: int,
             tolerance: float) -> optuna.Study:
    """One configured study through :func:`qdlib.tuning.studies.tune` (a two-dot study's
    :func:`~qdlib.tuning.studies.tune_study`, an array's ``tune_lattice``), in memory."""
    from qdlib.cli import load_study_inputs
    from qdlib.material import Material
    from qdlib.states.sites import HubbardSettings
    from qdlib.tuning.settings import BOSettings, StudySpec
    from qdlib.tuning.studies import StudyContext, tune

    cfg = real.config(sampler, max_trials, tolerance)
    inputs = load_study_inputs(cfg, real.study, real.results, configfile=real.config_path)
    spec = StudySpec.from_config(real.study, cfg["bo"]["studies"][real.study])
    context = StudyContext(
        bounds_V=cfg["trainset"]["bounds_V"],
        hubbard=HubbardSettings.from_config(qconfig.design_hubbard(cfg, spec.design)),
        material=Material.from_config(cfg["material"]),
        storage=optuna.storages.InMemoryStorage(),
        label=cfg["labels"]["label"],
    )
    study, _, _ = tune(inputs, spec=spec, bo=BOSettings.from_config(cfg["bo"]), context=context,
                       mode=mode, seed=seed)
    return study


def run_one(spec: str | RealStudy | None, config: str, seed: int, max_trials: int,
            tolerance: float) -> dict:
    """One study; returns its trials-to-target (None if not reached) and sampler times."""
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    sampler, mode = CONFIGS[config]
    start = time.perf_counter()
    if isinstance(spec, RealStudy):
        study = run_real(spec, sampler, mode, seed, max_trials, tolerance)
    else:
        problem = load_problem(spec)
        plan = StudyPlan(
            space=problem.space,
            targets=Targets(t_meV=problem.t_target_meV, t_tolerance=tolerance),
            n_trials=max_trials,
            sampling=Sampling(mode=mode, sampler=sampler, seed=seed),
            study_name=f"{config}-{seed}",
        )
        study = engine.run_study(problem.evaluate, plan)
    summary = results.study_summary(study)
    table = results.trial_table(study)
    accepted = table.accepted.astype(bool)
    target = np.atleast_1d(summary["t_target_meV"])[0]
    errors = np.abs(np.abs(table.t_meV[accepted, 0]) / target - 1)
    return {
        "config": config,
        "seed": seed,
        "trials_to_target": summary["trials_to_target"],
        "accepted_fraction": summary["accepted_fraction"],
        "best_error": float(np.nanmin(errors)) if errors.size else None,
        "sample_time_s": table.sample_time_s,
        "wall_s": time.perf_counter() - start,
    }


def time_bins(max_trials: int) -> list[tuple[int, int]]:
    """Trial-number ranges ``(first, last)``, 1-based, up to ``max_trials``."""
    edges = [0, *(e for e in TIME_EDGES if e < max_trials), max_trials]
    return [(lo + 1, hi) for lo, hi in itertools.pairwise(edges)]


def report(runs: list[dict], configs: list[str], max_trials: int, tolerance: float) -> None:
    print(f"\ntrials to | |t|/t~ - 1 | <= {tolerance:g} (max {max_trials} trials a study)")
    print(f"{'config':15s} {'reached':>8s} {'median':>8s} {'min-max':>11s} {'accepted':>9s}"
          f" {'best err':>9s} {'wall s':>7s}   trials of each seed")
    for config in configs:
        rows = sorted((r for r in runs if r["config"] == config), key=lambda r: r["seed"])
        n = [r["trials_to_target"] for r in rows]
        censored = np.array([max_trials + 1 if k is None else k for k in n], dtype=float)

        def shown(x: float | None) -> str:
            return f">{max_trials}" if x is None or x > max_trials else f"{x:g}"

        med = shown(results.median_trials(n))
        spread = f"{shown(censored.min())}-{shown(censored.max())}"
        acc = np.mean([r["accepted_fraction"] for r in rows])
        wall = np.mean([r["wall_s"] for r in rows])
        best = np.median([np.inf if r["best_error"] is None else r["best_error"] for r in rows])
        seeds = " ".join("-" if k is None else str(k) for k in n)
        errs = " ".join("-" if r["best_error"] is None else f"{r['best_error']:.3f}" for r in rows)
        print(f"{config:15s} {sum(k is not None for k in n):>4d}/{len(n):<3d} {med:>8s}"
              f" {spread:>11s} {acc:>9.2f} {best:>9.3f} {wall:>7.1f}   {seeds}   "
              f"(best |t/t~ - 1|: {errs})")
    bins = time_bins(max_trials)
    print("\nsampler time per trial (s), median over the seeds' trials in each range")
    print(f"{'config':15s} " + " ".join(f"{f'{a}-{b}':>10s}" for a, b in bins))
    for config in configs:
        times = [r["sample_time_s"] for r in runs if r["config"] == config]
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
    parser.add_argument("--config", default=None, help="real physics: a config file")
    parser.add_argument("--study", default=None, help="real physics: a name under bo.studies")
    parser.add_argument("--results", default="results", help="the workflow's results folder")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config key (dotted), e.g. bo.warm_start_trials=0")
    args = parser.parse_args()
    if (args.config is None) != (args.study is None) or (args.config and args.objective):
        parser.error("give --config with --study (real physics), or --objective, or neither")
    configs = args.configs.split(",")
    unknown = sorted(set(configs) - set(CONFIGS))
    if unknown:
        parser.error(f"unknown configs {unknown}; choose from {list(CONFIGS)}")
    spec = (RealStudy(args.config, args.study, args.results, tuple(args.set))
            if args.config else args.objective)
    if isinstance(spec, RealStudy):
        spec.config("gp", args.max_trials, args.tolerance)  # a bad config fails before any job
        print(f"real physics: study {args.study!r} of {args.config}, overrides {args.set}")
    jobs = [(spec, c, s, args.max_trials, args.tolerance)
            for c in configs for s in range(args.seeds)]
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(run_one, *zip(*jobs, strict=True)))
    report(results, configs, args.max_trials, args.tolerance)
    print(f"\ntotal {time.perf_counter() - start:.0f} s with {args.workers} worker(s)")


if __name__ == "__main__":
    main()
