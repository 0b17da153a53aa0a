"""Benchmark: the SVM trained on each label, scored on one held-out split against the model label.

What BO gets from its filter is the share of accepted X that hold a two-site model (the others
score the penalty, :mod:`qdlib.tuning.physics`) and the share of the valid region it keeps.
This script fits one :class:`qdlib.states.svm.VoltageFilter` per label (``model``, ``strict``,
``paper``) on the same training rows of a training set, with the config's ``svm`` block, and
scores every filter on the same held-out rows (the split stratified by ``label_model``): against
its own label and against ``label_model``. It also counts, among the accepted samples with the
lowest tunnel barrier (the warm-start pool, :mod:`qdlib.tuning.warm_start`), those without a
model.

Run: ``.venv/bin/python benchmarks/labels.py results/model/trainset.nc [--config
config/config.yaml] [--labels model strict paper]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from qdlib import io
from qdlib.config import load
from qdlib.states import svm
from qdlib.states.svm import VoltageFilter, evaluate, train_test_rows
from qdlib.tuning.warm_start import tunnel_barrier_meV

_SHOWN = ("accepted_fraction", "precision", "acceptance_success", "rejection_success",
          "balanced_accuracy")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trainset", help="a trainset.nc with label_model")
    parser.add_argument("--config", nargs="*", default=[], help="config files (default run)")
    parser.add_argument("--labels", nargs="+", default=["model", "strict", "paper"])
    args = parser.parse_args()
    cfg = load(*args.config)
    ds = io.load(args.trainset)
    n = ds.sizes["sample"]
    strict, checked = ds["label_strict"].values == 1, ds["model_checked"].values == 1
    invalid = checked & (ds["model_valid"].values == 0)
    print(f"{n} samples: accepted paper {int(ds['label_paper'].sum())}, strict "
          f"{int(strict.sum())}, model {int(ds['label_model'].sum())}; "
          f"{int(invalid.sum())} of {int(checked.sum())} strict-accepted "
          f"({100 * invalid.sum() / max(checked.sum(), 1):.1f} %) hold no N-site model")

    barrier = tunnel_barrier_meV(ds)
    share = float(cfg["bo"]["warm_start_fraction"])
    for label in args.labels:
        accepted = np.flatnonzero(ds[f"label_{label}"].values == 1)
        keep = max(int(cfg["bo"]["warm_start_trials"]), math.ceil(share * accepted.size))
        pool = accepted[np.argsort(barrier[accepted], kind="stable")[:keep]]
        bad = int(np.sum(ds["label_model"].values[pool] == 0))
        print(f"warm-start pool of label {label}: {bad} of {pool.size} without a model")

    seed = int(cfg["seed"])
    X = ds["voltage"].transpose("sample", "gate").values
    gates = [str(g) for g in ds["gate"].values]
    truth = ds["label_model"].values.astype(int)
    params = svm.filter_params(cfg["svm"])
    train, test = train_test_rows(truth, params.pop("test_fraction"), seed)
    print(f"split: {train.size} train, {test.size} test ({int(truth[test].sum())} model-valid)")
    for label in args.labels:
        y = ds[f"label_{label}"].values.astype(int)
        start = time.perf_counter()
        model = VoltageFilter(seed=seed, n_jobs=int(cfg["svm"]["n_jobs"]), **params)
        model.fit(X[train], y[train], gates=gates)
        seconds = time.perf_counter() - start
        own = evaluate(model, X[test], y[test], gates=gates)
        vs_model = evaluate(model, X[test], truth[test], gates=gates)
        print(f"label {label} ({seconds:.0f} s, {model.best_params_}):")
        for name, scores in (("own label", own), ("vs model", vs_model)):
            shown = ", ".join(f"{k} {scores[k]:.4f}" for k in _SHOWN)
            print(f"  {name}: {shown}, confusion {scores['confusion_matrix']}")


if __name__ == "__main__":
    main()
