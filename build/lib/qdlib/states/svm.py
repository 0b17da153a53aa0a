"""RBF support-vector filter of gate voltages (paper section II).

:class:`VoltageFilter` is ``Pipeline(StandardScaler, SVC(kernel="rbf"))`` with ``C``,
``gamma`` and ``class_weight`` chosen by stratified cross-validation. It remembers the gates
it was trained on, in order, and refuses voltages of another width or gate order.

Cost. An RBF ``SVC`` fit grows roughly as ``n^2`` in the training size, and a grid search
multiplies one fit by (grid points x folds). So the search runs on a stratified subsample
of at most ``cv_max_samples`` rows, and the chosen hyperparameters are refitted once on the
whole training set. Measured on the default model design (4e4 training samples, 1-2%
accepted): one fit takes 1-15 s over the default grid (up to ~50 s at ``C = 1e5``), the
default search (32 points x 3 folds on 1e4 rows) 25-45 s with two jobs. Hyperparameters
tuned on fewer samples favour a smoother boundary than the full set could carry; the
learning curve shows what that costs.

Scores. About 2% of uniform voltage samples are accepted, so overall accuracy says little
(rejecting everything scores 98%). :func:`evaluate` also reports the rejection success
(true-negative rate), the acceptance success (recall), precision and balanced accuracy; the
search maximises the Matthews correlation by default, which punishes false acceptances
and false rejections alike, where balanced accuracy tolerates many false acceptances.

File I/O is confined to :func:`save_model` and :func:`load_model`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import joblib
import numpy as np
import xarray as xr
from numpy.typing import ArrayLike
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.model_selection import GridSearchCV, StratifiedKFold, train_test_split
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.utils.validation import check_is_fitted

from qdlib.io import atomic_write

__all__ = [
    "VoltageFilter",
    "evaluate",
    "learning_curve",
    "load_model",
    "save_model",
    "train_and_evaluate",
    "train_test_rows",
]

Label = Literal["model", "strict", "paper"]
_LABELS = ("model", "strict", "paper")

# Scores of evaluate() that the learning curve tabulates (all dimensionless fractions).
_SCORES = {
    "accepted_fraction": "fraction of test samples the filter accepts",
    "accuracy": "overall accuracy",
    "rejection_success": "rejection success (true-negative rate)",
    "acceptance_success": "acceptance success (recall, true-positive rate)",
    "precision": "precision (accepted samples truly acceptable)",
    "balanced_accuracy": "balanced accuracy",
}


class VoltageFilter(ClassifierMixin, BaseEstimator):
    """RBF SVM classifying gate-voltage vectors as acceptable (1) or not (0).

    Parameters
    ----------
    C_grid
        Candidate SVC regularisation constants ``C`` (> 0).
    gamma_grid
        Candidate RBF widths ``gamma`` (> 0) in units of the standardised voltages:
        ``exp(-gamma |x - x'|^2)`` with each gate scaled to zero mean and unit variance.
    class_weight_grid
        Candidate ``class_weight`` of the SVC: ``None``, ``"balanced"`` or a mapping
        ``{0: w0, 1: w1}``.
    cv_folds
        Folds of the stratified cross-validation, >= 2.
    cv_max_samples
        The search uses a stratified subsample of at most this many training rows.
    scoring
        scikit-learn scorer name maximised by the search.
    cache_size_mb
        libsvm kernel cache per fit, MB.
    seed
        Seeds the subsample and the folds, an integer >= 0.
    n_jobs
        Parallel fits of the search (scikit-learn convention, ``-1`` all cores).

    Attributes
    ----------
    gates_
        Gate names of the voltage columns, in training order.
    pipeline_
        The fitted ``Pipeline(StandardScaler, SVC)``.
    best_params_
        ``{"C", "gamma", "class_weight"}`` chosen.
    cv_score_
        Mean cross-validated ``scoring`` of the chosen parameters (NaN without a search).
    n_cv_samples_
        Rows of the search subsample (0 without a search).
    cv_seconds_, fit_seconds_
        Wall time of the search and of the final fit, s.
    classes_
        ``[0, 1]``.
    n_features_in_
        Number of gates.

    Notes
    -----
    With a single grid point no search is run: give one value per grid to refit known
    hyperparameters.
    """

    def __init__(
        self,
        *,
        C_grid: Sequence[float] = (10.0, 100.0, 1e3, 1e4),
        gamma_grid: Sequence[float] = (0.03, 0.1, 0.3, 1.0),
        class_weight_grid: Sequence[str | Mapping[int, float] | None] = (None, "balanced"),
        cv_folds: int = 3,
        cv_max_samples: int = 10_000,
        scoring: str = "matthews_corrcoef",
        cache_size_mb: float = 500.0,
        seed: int = 0,
        n_jobs: int | None = None,
    ) -> None:
        self.C_grid = C_grid
        self.gamma_grid = gamma_grid
        self.class_weight_grid = class_weight_grid
        self.cv_folds = cv_folds
        self.cv_max_samples = cv_max_samples
        self.scoring = scoring
        self.cache_size_mb = cache_size_mb
        self.seed = seed
        self.n_jobs = n_jobs

    def fit(self, X: ArrayLike | xr.DataArray, y: ArrayLike, *,
            gates: Sequence[str] | None = None) -> VoltageFilter:
        """Choose the hyperparameters by cross-validation, then fit on all of ``X``.

        Parameters
        ----------
        X
            ``(n, n_gates)`` voltages in V; a DataArray with a ``gate`` dimension names its
            gates itself.
        y
            ``(n,)`` labels, 1 (or True) for accepted.
        gates
            Gate names of the columns (required for a plain array).

        Returns
        -------
        VoltageFilter
            ``self``, fitted.
        """
        self._check_params()
        X, names = _as_matrix(X, gates)
        if names is None:
            raise ValueError("fit needs gate names: pass gates=[...] or a DataArray with a "
                             "'gate' coordinate")
        y = _as_labels(y, len(X))
        n_pos = int(y.sum())
        if n_pos == 0 or n_pos == len(y):
            raise ValueError(f"training labels need both classes, got {n_pos} of {len(y)} "
                             "accepted")

        grid = {
            "svc__C": [float(c) for c in self.C_grid],
            "svc__gamma": [float(g) for g in self.gamma_grid],
            "svc__class_weight": list(self.class_weight_grid),
        }
        base = _pipeline(self.cache_size_mb)
        start = time.perf_counter()
        if np.prod([len(v) for v in grid.values()]) > 1:
            rows = _stratified_order(y, self.seed)[: self.cv_max_samples]
            n_pos_cv = int(y[rows].sum())
            if min(n_pos_cv, len(rows) - n_pos_cv) < self.cv_folds:
                raise ValueError(
                    f"the search subsample has {n_pos_cv} accepted of {len(rows)} rows: "
                    f"each class needs >= cv_folds = {self.cv_folds}"
                )
            search = GridSearchCV(
                base, grid, scoring=self.scoring, n_jobs=self.n_jobs, refit=False,
                cv=StratifiedKFold(self.cv_folds, shuffle=True, random_state=self.seed),
            )
            search.fit(X[rows], y[rows])
            params = search.best_params_
            self.cv_score_ = float(search.best_score_)
            self.n_cv_samples_ = len(rows)
        else:
            params = {key: values[0] for key, values in grid.items()}
            self.cv_score_ = float("nan")
            self.n_cv_samples_ = 0
        self.cv_seconds_ = time.perf_counter() - start

        start = time.perf_counter()
        self.pipeline_ = base.set_params(**params).fit(X, y)
        self.fit_seconds_ = time.perf_counter() - start
        self.best_params_ = {key.removeprefix("svc__"): value for key, value in params.items()}
        self.gates_ = names
        self.classes_ = np.array([0, 1])
        self.n_features_in_ = len(names)
        return self

    def predict(self, X: ArrayLike | xr.DataArray, *,
                gates: Sequence[str] | None = None) -> np.ndarray:
        """``(n,)`` predicted labels, 1 for accepted, for ``(n, n_gates)`` voltages in V.

        ``gates`` (or a DataArray's ``gate`` coordinate) must repeat :attr:`gates_` in order;
        a plain array without names is checked by width only.
        """
        X = self._validated(X, gates)  # first: it raises NotFittedError before fit
        return self.pipeline_.predict(X)

    def decision_function(self, X: ArrayLike | xr.DataArray, *,
                          gates: Sequence[str] | None = None) -> np.ndarray:
        """``(n,)`` signed SVM decision values: > 0 accepted, < 0 rejected.

        The value is the RBF expansion ``sum_i a_i y_i k(x_i, x) + b`` (dimensionless, about
        +-1 at the margins), usable as a smooth constraint. Gate checks as :meth:`predict`.
        """
        X = self._validated(X, gates)
        return self.pipeline_.decision_function(X)

    def _validated(self, X: ArrayLike | xr.DataArray, gates: Sequence[str] | None) -> np.ndarray:
        check_is_fitted(self, "pipeline_")
        X, names = _as_matrix(X, gates)
        if X.shape[1] != len(self.gates_):
            raise ValueError(
                f"this filter takes {len(self.gates_)} voltages (gates {list(self.gates_)}), "
                f"got {X.shape[1]} per row"
            )
        if names is not None and names != self.gates_:
            raise ValueError(
                f"gate order {list(names)} differs from the training order {list(self.gates_)}"
            )
        return X

    def _check_params(self) -> None:
        for name in ("C_grid", "gamma_grid"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.ndim != 1 or values.size == 0 or not np.all(values > 0):
                raise ValueError(f"{name} must be a non-empty list of values > 0, got "
                                 f"{getattr(self, name)!r}")
        if len(self.class_weight_grid) == 0:
            raise ValueError("class_weight_grid is empty")
        if not (isinstance(self.cv_folds, int | np.integer) and self.cv_folds >= 2):
            raise ValueError(f"cv_folds must be an integer >= 2, got {self.cv_folds!r}")
        if not (isinstance(self.cv_max_samples, int | np.integer)
                and self.cv_max_samples >= 2 * self.cv_folds):
            raise ValueError(f"cv_max_samples must be an integer >= 2 cv_folds, got "
                             f"{self.cv_max_samples!r}")
        if not (isinstance(self.seed, int | np.integer) and self.seed >= 0):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")


def evaluate(model: VoltageFilter, X_test: ArrayLike | xr.DataArray, y_test: ArrayLike,
             *, gates: Sequence[str] | None = None) -> dict[str, Any]:
    """Scores of ``model`` on a held-out set.

    Parameters
    ----------
    model
        A fitted filter.
    X_test
        ``(n, n_gates)`` voltages in V (see :meth:`VoltageFilter.predict` for ``gates``).
    y_test
        ``(n,)`` true labels, 1 for accepted.

    Returns
    -------
    dict
        JSON-ready: ``n_test``, ``n_test_accepted`` (true), ``true_accepted_fraction``,
        ``accepted_fraction`` (predicted), ``accuracy``, ``rejection_success`` (TN / (TN +
        FP)), ``acceptance_success`` (TP / (TP + FN)), ``precision`` (TP / (TP + FP)),
        ``balanced_accuracy`` and ``confusion_matrix`` ``[[TN, FP], [FN, TP]]`` (rows
        true, columns predicted). A ratio with a zero denominator is NaN.
    """
    y_true = _as_labels(y_test, None)
    y_pred = model.predict(X_test, gates=gates)
    if len(y_pred) != len(y_true):
        raise ValueError(f"{len(y_pred)} voltage rows but {len(y_true)} labels")
    if len(y_true) == 0:
        raise ValueError("the test set is empty")
    tp = int(np.sum((y_true == 1) & (y_pred == 1)))
    tn = int(np.sum((y_true == 0) & (y_pred == 0)))
    fp = int(np.sum((y_true == 0) & (y_pred == 1)))
    fn = int(np.sum((y_true == 1) & (y_pred == 0)))
    n = tp + tn + fp + fn
    rejection, acceptance = _ratio(tn, tn + fp), _ratio(tp, tp + fn)
    return {
        "n_test": n,
        "n_test_accepted": tp + fn,
        "true_accepted_fraction": (tp + fn) / n,
        "accepted_fraction": (tp + fp) / n,
        "accuracy": (tp + tn) / n,
        "rejection_success": rejection,
        "acceptance_success": acceptance,
        "precision": _ratio(tp, tp + fp),
        "balanced_accuracy": (rejection + acceptance) / 2,
        "confusion_matrix": [[tn, fp], [fn, tp]],
    }


def train_and_evaluate(
    trainset: xr.Dataset,
    *,
    label: Label = "strict",
    test_fraction: float = 0.2,
    seed: int = 0,
    n_jobs: int | None = None,
    **filter_params: Any,
) -> tuple[VoltageFilter, dict[str, Any]]:
    """Fit a filter on a stratified training split of a training set and score the rest.

    Parameters
    ----------
    trainset
        As gathered by :func:`qdlib.states.trainset.gather`: ``voltage`` (sample, gate) in V and
        the 0/1 labels ``label_model``, ``label_strict``, ``label_paper`` (sample).
    label
        ``"model"`` (strict and a valid N-site model), ``"strict"`` (separate wells
        required) or ``"paper"``: trains on ``label_{label}``.
    test_fraction
        Held-out share, in (0, 1); the split is stratified by the label.
    seed
        Seeds the split, the search subsample and the folds.
    n_jobs
        Parallel fits of the search.
    **filter_params
        Other :class:`VoltageFilter` parameters (grids, ``cv_folds``, ``cv_max_samples``...).

    Returns
    -------
    model, metrics
        The fitted filter and the scores of :func:`evaluate` on the test split plus the
        label, gates, split sizes, chosen ``C``, ``gamma``, ``class_weight``, the search
        score and subsample size, the number of support vectors and the times in s.
    """
    X, y, gates = _xy(trainset, label)
    train, test = train_test_rows(y, test_fraction, seed)
    model = VoltageFilter(seed=seed, n_jobs=n_jobs, **filter_params).fit(X[train], y[train],
                                                                       gates=gates)
    metrics = evaluate(model, X[test], y[test], gates=gates)
    metrics.update(
        label=label,
        gates=list(gates),
        test_fraction=float(test_fraction),
        seed=int(seed),
        n_train=len(train),
        n_train_accepted=int(y[train].sum()),
        **_fit_summary(model),
    )
    return model, metrics


def learning_curve(
    trainset: xr.Dataset,
    sizes: Sequence[int],
    *,
    label: Label = "strict",
    test_fraction: float = 0.2,
    seed: int = 0,
    n_jobs: int | None = None,
    **filter_params: Any,
) -> xr.Dataset:
    """Scores on one fixed test split against the training-set size (paper Fig. 2f).

    The training sets are nested stratified prefixes of the training split (the class
    shares stay those of the whole set), each with its own hyperparameter search.

    Parameters
    ----------
    trainset, label, test_fraction, seed, n_jobs, **filter_params
        As :func:`train_and_evaluate`.
    sizes
        Training-set sizes, increasing, each at most the training split.

    Returns
    -------
    xarray.Dataset
        Dim ``train_size``: the scores of :func:`evaluate` (``accepted_fraction`` is the
        share of test samples predicted accepted), the chosen ``C``, ``gamma``,
        ``class_weight``, ``n_train_accepted``, ``n_support``, ``fit_seconds``; the test
        set's true accepted fraction as ``true_accepted_fraction``.
    """
    X, y, gates = _xy(trainset, label)
    train, test = train_test_rows(y, test_fraction, seed)
    sizes = [int(s) for s in sizes]
    if not sizes or sizes != sorted(set(sizes)) or sizes[0] < 1 or sizes[-1] > len(train):
        raise ValueError(f"sizes must increase within [1, {len(train)}] (the training "
                         f"split), got {sizes}")
    order = train[_stratified_order(y[train], seed)]
    rows = []
    for size in sizes:
        subset = order[:size]
        model = VoltageFilter(seed=seed, n_jobs=n_jobs, **filter_params).fit(
            X[subset], y[subset], gates=gates)
        scores = evaluate(model, X[test], y[test], gates=gates)
        rows.append({**scores, **_fit_summary(model), "n_train_accepted": int(y[subset].sum())})

    def column(key: str) -> np.ndarray:
        return np.array([row[key] for row in rows])

    dim = ("train_size",)
    data = {key: (dim, column(key), {"units": "1", "long_name": long_name})
            for key, long_name in _SCORES.items()}
    data |= {
        "C": (dim, column("C"), {"units": "1", "long_name": "chosen SVC C"}),
        "gamma": (dim, column("gamma"), {
            "units": "1", "long_name": "chosen RBF gamma (standardised voltages)"}),
        "class_weight": (dim, column("class_weight").astype(str), {
            "units": "1", "long_name": "chosen SVC class_weight"}),
        "n_train_accepted": (dim, column("n_train_accepted"), {
            "units": "1", "long_name": "accepted samples in the training set"}),
        "n_support": (dim, column("n_support"), {"units": "1", "long_name": "support vectors"}),
        "fit_seconds": (dim, column("cv_seconds") + column("fit_seconds"), {
            "units": "s", "long_name": "wall time of the search and the fit"}),
        "true_accepted_fraction": ((), rows[0]["true_accepted_fraction"], {
            "units": "1", "long_name": "fraction of test samples truly acceptable"}),
    }
    return xr.Dataset(
        data,
        coords={"train_size": ("train_size", np.array(sizes), {
            "units": "1", "long_name": "training-set size"})},
        attrs={"label": label, "seed": int(seed), "test_fraction": float(test_fraction),
               "n_test": len(test), "gates": " ".join(gates)},
    )


def save_model(model: VoltageFilter, path: str | os.PathLike) -> Path:
    """Write a fitted filter with joblib, atomically (a temporary file, then ``os.replace``).

    Parent folders are created. Returns the path.
    """
    if not isinstance(model, VoltageFilter):
        raise TypeError(f"expected a VoltageFilter, got {type(model).__name__}")
    check_is_fitted(model, "pipeline_")
    with atomic_write(path) as tmp:
        joblib.dump(model, tmp)
    return Path(path)


def load_model(path: str | os.PathLike) -> VoltageFilter:
    """Read a filter written by :func:`save_model`.

    joblib files are pickles: load only files this workflow wrote. scikit-learn warns
    (``InconsistentVersionWarning``) when the file comes from another scikit-learn version.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such model file: {path}")
    model = joblib.load(path)
    if not isinstance(model, VoltageFilter):
        raise ValueError(f"{path} holds a {type(model).__name__}, not a VoltageFilter")
    check_is_fitted(model, "pipeline_")
    return model


def _pipeline(cache_size_mb: float) -> Pipeline:
    return Pipeline([
        ("scale", StandardScaler()),
        ("svc", SVC(kernel="rbf", cache_size=float(cache_size_mb))),
    ])


def _as_matrix(X: ArrayLike | xr.DataArray,
               gates: Sequence[str] | None) -> tuple[np.ndarray, tuple[str, ...] | None]:
    """``(n, n_gates)`` float voltages and the gate names, if known."""
    names = None if gates is None else tuple(str(g) for g in gates)
    if isinstance(X, xr.DataArray):
        if X.ndim != 2 or "gate" not in X.dims:
            raise ValueError(f"a DataArray of voltages needs dims (sample, 'gate'), got {X.dims}")
        own = tuple(str(g) for g in X["gate"].values)
        if names is not None and names != own:
            raise ValueError(f"gates={list(names)} contradicts the DataArray's gates {list(own)}")
        names, X = own, X.transpose(..., "gate").values
    M = np.asarray(X, dtype=float)
    if M.ndim != 2:
        raise ValueError(f"voltages must be a 2D (n, n_gates) array, got shape {M.shape}")
    if names is not None and len(names) != M.shape[1]:
        raise ValueError(f"{len(names)} gate names {list(names)} for {M.shape[1]} columns")
    if names is not None and len(set(names)) != len(names):
        raise ValueError(f"repeated gate names {list(names)}")
    if not np.all(np.isfinite(M)):
        raise ValueError("voltages contain NaN or inf")
    return M, names


def _as_labels(y: ArrayLike, n: int | None) -> np.ndarray:
    labels = np.asarray(y)
    if labels.ndim != 1 or (n is not None and labels.size != n):
        raise ValueError(f"labels must be a 1D array of {n or 'n'} values, got {labels.shape}")
    if not np.all(np.isin(labels, (0, 1))):
        raise ValueError("labels must be 0/1 (or booleans)")
    return labels.astype(np.int64)


def _xy(trainset: xr.Dataset, label: str) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    if label not in _LABELS:
        raise ValueError(f"label must be one of {_LABELS}, got {label!r}")
    if f"label_{label}" not in trainset:
        raise ValueError(
            f"the training set has no label_{label} (written before that label existed?): "
            "rebuild it, or train on another label"
        )
    gates = tuple(str(g) for g in trainset["gate"].values)
    X, _ = _as_matrix(trainset["voltage"].transpose("sample", "gate"), gates)
    return X, _as_labels(trainset[f"label_{label}"].values, len(X)), gates


def train_test_rows(
    y: np.ndarray, test_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Sorted row indices ``(train, test)`` of the stratified held-out split.

    The split :func:`train_and_evaluate` and :func:`learning_curve` score on, for the same
    labels, ``test_fraction`` and ``seed``: the figures use it to show held-out samples only.
    """
    if not 0 < test_fraction < 1:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction!r}")
    train, test = train_test_split(np.arange(len(y)), test_size=test_fraction, stratify=y,
                                   random_state=seed)
    return np.sort(train), np.sort(test)


def _stratified_order(y: np.ndarray, seed: int) -> np.ndarray:
    """A permutation of ``0 ... n - 1`` whose every prefix keeps the class shares of ``y``.

    Within each class the rows are shuffled and the ``k``-th of ``n_c`` placed at
    ``(k + u) / n_c``, ``u`` uniform in [0, 1): sorted together, a prefix of length ``m``
    holds ``m n_c / n`` rows of each class to within one.
    """
    rng = np.random.default_rng(seed)
    key = np.empty(len(y))
    for c in np.unique(y):
        rows = rng.permutation(np.flatnonzero(y == c))
        key[rows] = (np.arange(rows.size) + rng.random(rows.size)) / rows.size
    return np.argsort(key, kind="stable")


def _fit_summary(model: VoltageFilter) -> dict[str, Any]:
    cw = model.best_params_["class_weight"]
    return {
        "C": float(model.best_params_["C"]),
        "gamma": float(model.best_params_["gamma"]),
        "class_weight": cw if cw is None or isinstance(cw, str) else {int(k): float(v)
                                                                      for k, v in cw.items()},
        "cv_scoring": model.scoring,
        "cv_score": model.cv_score_,
        "n_cv_samples": model.n_cv_samples_,
        "n_support": int(model.pipeline_.named_steps["svc"].n_support_.sum()),
        "cv_seconds": model.cv_seconds_,
        "fit_seconds": model.fit_seconds_,
    }


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator else float("nan")


def svm_slices(config: Mapping[str, Any]) -> dict[str, Any]:
    """What fitting the SVM reads of ``config``, as ``svm_metrics.json`` records it: the
    ``svm`` block (its pitch check's sample count aside: it does not refit), the label it is
    trained on, and the seed."""
    return {
        "svm": {k: v for k, v in config["svm"].items() if k != "pitch_check_samples"},
        "label": config["labels"]["label"],
        "seed": config["seed"],
    }


def filter_params(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """:class:`VoltageFilter` search settings and the test split from the ``svm`` config block."""
    return {
        "test_fraction": float(cfg["test_fraction"]),
        "C_grid": list(cfg["C_grid"]),
        "gamma_grid": list(cfg["gamma_grid"]),
        "class_weight_grid": list(cfg["class_weight_grid"]),
        "cv_folds": int(cfg["cv_folds"]),
        "cv_max_samples": int(cfg["cv_max_samples"]),
    }
