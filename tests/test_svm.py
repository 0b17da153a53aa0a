"""The SVM voltage filter on a synthetic set with a known boundary (a ball, imbalanced)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose, assert_array_equal
from sklearn import metrics as skm

from qdlib.io import missing_attributes
from qdlib.states.svm import (
    VoltageFilter,
    evaluate,
    learning_curve,
    load_model,
    save_model,
    train_and_evaluate,
    train_test_rows,
)

GATES = ("B0", "P0", "B1", "P1", "B2")
CENTRE = np.array([0.5, 0.0, -0.5, 0.0, 0.3])
RADIUS = 1.5  # ~4% of the box [-2, 2]^5
FAST = dict(C_grid=(10.0, 100.0), gamma_grid=(0.3, 1.0), class_weight_grid=(None,))


def ball(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Voltages uniform in [-2, 2]^5 V, accepted inside the ball."""
    X = np.random.default_rng(seed).uniform(-2.0, 2.0, (n, len(GATES)))
    return X, (np.linalg.norm(X - CENTRE, axis=1) < RADIUS).astype(np.int8)


def as_trainset(X: np.ndarray, y: np.ndarray) -> xr.Dataset:
    return xr.Dataset(
        {"voltage": (("sample", "gate"), X), "label_strict": ("sample", y),
         "label_paper": ("sample", np.ones_like(y) - (np.arange(len(y)) % 3 == 0))},
        coords={"sample": np.arange(len(y)), "gate": list(GATES)},
    )


@pytest.fixture(scope="module")
def fitted() -> VoltageFilter:
    X, y = ball(2000, seed=0)
    return VoltageFilter(**FAST, seed=0).fit(X, y, gates=GATES)


class Preset:
    """Stands in for a model: predicts given labels."""

    def __init__(self, y_pred: np.ndarray) -> None:
        self.y_pred = y_pred

    def predict(self, X: np.ndarray, gates=None) -> np.ndarray:
        return self.y_pred


def test_metrics_match_hand_computation():
    y_true = np.array([1, 1, 1, 0, 0, 0, 0, 0, 0, 0])
    y_pred = np.array([1, 1, 0, 1, 0, 0, 0, 0, 0, 0])  # TP 2, FN 1, FP 1, TN 6
    m = evaluate(Preset(y_pred), np.zeros((10, 5)), y_true)
    assert m["confusion_matrix"] == [[6, 1], [1, 2]]
    assert (m["n_test"], m["n_test_accepted"]) == (10, 3)
    assert_allclose(m["accuracy"], 0.8)
    assert_allclose(m["rejection_success"], 6 / 7)
    assert_allclose(m["acceptance_success"], 2 / 3)
    assert_allclose(m["precision"], 2 / 3)
    assert_allclose(m["balanced_accuracy"], (6 / 7 + 2 / 3) / 2)
    assert_allclose(m["accepted_fraction"], 0.3)
    assert_allclose(m["true_accepted_fraction"], 0.3)


def test_metrics_agree_with_scikit_learn_and_handle_no_acceptance():
    rng = np.random.default_rng(4)
    y_true = (rng.random(500) < 0.05).astype(int)
    y_pred = np.where(rng.random(500) < 0.1, 1 - y_true, y_true)
    m = evaluate(Preset(y_pred), np.zeros((500, 5)), y_true)
    assert m["confusion_matrix"] == skm.confusion_matrix(y_true, y_pred).tolist()
    assert_allclose(m["balanced_accuracy"], skm.balanced_accuracy_score(y_true, y_pred))
    assert_allclose(m["precision"], skm.precision_score(y_true, y_pred))
    assert_allclose(m["acceptance_success"], skm.recall_score(y_true, y_pred))
    assert_allclose(m["rejection_success"], skm.recall_score(y_true, y_pred, pos_label=0))
    none = evaluate(Preset(np.zeros(500, int)), np.zeros((500, 5)), y_true)
    assert np.isnan(none["precision"]) and none["rejection_success"] == 1.0


def test_filter_learns_the_ball(fitted):
    X, y = ball(4000, seed=1)
    m = evaluate(fitted, X, y, gates=GATES)
    assert m["accuracy"] > 0.98
    assert m["rejection_success"] > 0.98
    assert m["balanced_accuracy"] > 0.9
    assert abs(m["accepted_fraction"] - m["true_accepted_fraction"]) < 0.01
    assert fitted.gates_ == GATES and fitted.n_features_in_ == 5
    assert set(fitted.best_params_) == {"C", "gamma", "class_weight"}
    assert fitted.n_cv_samples_ == 2000 and 0 < fitted.cv_score_ <= 1
    assert_array_equal(fitted.decision_function(X) > 0, fitted.predict(X) == 1)


def test_wrong_width_or_gate_order_raises(fitted):
    X, _ = ball(10, seed=2)
    with pytest.raises(ValueError, match="takes 5 voltages"):
        fitted.predict(X[:, :4])
    with pytest.raises(ValueError, match="gate order"):
        fitted.predict(X, gates=GATES[::-1])
    with pytest.raises(ValueError, match="gate order"):
        fitted.decision_function(X[:, ::-1], gates=GATES[::-1])
    da = xr.DataArray(X, dims=("sample", "gate"), coords={"gate": list(GATES)})
    assert_array_equal(fitted.predict(da), fitted.predict(X, gates=GATES))
    with pytest.raises(ValueError, match="gate order"):
        fitted.predict(da.isel(gate=[1, 0, 2, 3, 4]))
    with pytest.raises(ValueError, match="contradicts"):
        fitted.predict(da, gates=("P0", *GATES[1:]))


def test_fit_rejects_bad_input():
    X, y = ball(200, seed=3)
    with pytest.raises(ValueError, match="gate names"):
        VoltageFilter(**FAST).fit(X, y)
    with pytest.raises(ValueError, match="both classes"):
        VoltageFilter(**FAST).fit(X, np.zeros(200), gates=GATES)
    with pytest.raises(ValueError, match="gamma_grid"):
        VoltageFilter(gamma_grid=(0.0,)).fit(X, y, gates=GATES)
    with pytest.raises(ValueError, match="0/1"):
        VoltageFilter(**FAST).fit(X, 2 * y, gates=GATES)


def test_save_load_round_trip(fitted, tmp_path):
    path = save_model(fitted, tmp_path / "sub" / "svm.joblib")
    assert [p.name for p in path.parent.iterdir()] == ["svm.joblib"]  # no temp file left
    loaded = load_model(path)
    X, _ = ball(500, seed=5)
    assert_array_equal(loaded.predict(X), fitted.predict(X))
    assert_array_equal(loaded.decision_function(X), fitted.decision_function(X))
    assert loaded.gates_ == GATES and loaded.best_params_ == fitted.best_params_
    with pytest.raises(TypeError):
        save_model("not a model", tmp_path / "x.joblib")


def test_same_seed_gives_the_same_model(fitted):
    X, y = ball(2000, seed=0)
    again = VoltageFilter(**FAST, seed=0).fit(X, y, gates=GATES)
    probe, _ = ball(500, seed=6)
    assert again.best_params_ == fitted.best_params_
    assert_array_equal(again.decision_function(probe), fitted.decision_function(probe))


def test_search_runs_on_a_stratified_subsample():
    X, y = ball(3000, seed=7)
    model = VoltageFilter(**FAST, cv_max_samples=1000).fit(X, y, gates=GATES)
    assert model.n_cv_samples_ == 1000
    single = VoltageFilter(C_grid=(10.0,), gamma_grid=(0.3,), class_weight_grid=("balanced",))
    single.fit(X, y, gates=GATES)
    assert single.n_cv_samples_ == 0 and np.isnan(single.cv_score_)
    assert single.best_params_ == {"C": 10.0, "gamma": 0.3, "class_weight": "balanced"}


def test_train_and_evaluate_reports_sizes_and_hyperparameters():
    X, y = ball(2500, seed=8)
    model, m = train_and_evaluate(as_trainset(X, y), label="strict", test_fraction=0.2,
                                  seed=1, **FAST)
    assert isinstance(model, VoltageFilter) and model.gates_ == GATES
    assert (m["n_train"], m["n_test"]) == (2000, 500)
    # The split is stratified: the test set holds its share of the accepted samples.
    assert abs(m["n_test_accepted"] - 0.2 * y.sum()) <= 1
    assert m["n_train_accepted"] + m["n_test_accepted"] == y.sum()
    assert m["C"] in FAST["C_grid"] and m["gamma"] in FAST["gamma_grid"]
    assert m["label"] == "strict" and m["gates"] == list(GATES) and m["n_support"] > 0
    assert m["balanced_accuracy"] > 0.9
    with pytest.raises(ValueError, match="label"):
        train_and_evaluate(as_trainset(X, y), label="loose")


def test_the_label_names_the_variable_trained_on():
    """label="model" trains on label_model; a training set without it is refused clearly."""
    X, y = ball(1000, seed=4)
    fewer = y * (X[:, 1] > CENTRE[1])  # a subset of the accepted samples
    trainset = as_trainset(X, y).assign(label_model=("sample", fewer))
    _, m = train_and_evaluate(trainset, label="model", test_fraction=0.2, seed=0, **FAST)
    assert m["label"] == "model"
    assert m["n_train_accepted"] + m["n_test_accepted"] == fewer.sum() < y.sum()
    with pytest.raises(ValueError, match="no label_model"):
        train_and_evaluate(as_trainset(X, y), label="model", **FAST)


def test_learning_curve_dataset():
    X, y = ball(2500, seed=9)
    curve = learning_curve(as_trainset(X, y), [250, 2000], test_fraction=0.2, seed=0, **FAST)
    assert missing_attributes(curve) == []
    assert curve.sizes == {"train_size": 2}
    assert_array_equal(curve["train_size"], [250, 2000])
    # Nested stratified prefixes: the accepted share of every training set is the set's.
    assert_allclose(curve["n_train_accepted"] / curve["train_size"], y.mean(), atol=0.005)
    assert curve["balanced_accuracy"][-1] > curve["balanced_accuracy"][0] - 0.02
    assert abs(float(curve["accepted_fraction"][-1] - curve["true_accepted_fraction"])) < 0.02
    with pytest.raises(ValueError, match="sizes"):
        learning_curve(as_trainset(X, y), [3000], **FAST)


def test_train_test_rows_partition_stratified_and_seeded():
    y = np.r_[np.zeros(90, dtype=int), np.ones(10, dtype=int)]
    train, test = train_test_rows(y, 0.2, 3)
    assert np.array_equal(np.sort(np.r_[train, test]), np.arange(100))  # a partition
    assert len(test) == 20 and y[test].sum() == 2  # class shares kept
    assert np.all(np.diff(test) > 0)
    again = train_test_rows(y, 0.2, 3)
    assert np.array_equal(again[1], test)
    assert not np.array_equal(train_test_rows(y, 0.2, 4)[1], test)
    with pytest.raises(ValueError, match="test_fraction"):
        train_test_rows(y, 1.0, 0)
