"""Bayesian-optimisation machinery on a synthetic objective with a known optimum."""

from __future__ import annotations

import json
import math

import numpy as np
import optuna
import pytest
import torch
import tuning_args
from hypothesis import given, settings
from hypothesis import strategies as st
from optuna.trial import TrialState

from qdlib.io import missing_attributes
from qdlib.tuning import engine, results, storage
from qdlib.tuning.loss import PENALTY, Evaluation, Targets, loss, penalty, relative_error
from qdlib.tuning.space import SearchSpace

optuna.logging.set_verbosity(optuna.logging.WARNING)

T = 0.8  # target hopping (meV)
SPACE = SearchSpace.box(("B1",), voltage_bounds_V=(-2.0, 2.0), pitch_bounds_nm=(60.0, 140.0))


def synthetic(voltages_V: np.ndarray, pitch_nm: float) -> Evaluation:
    """log10(t/T) = B1 - (a - 100)/50: the target manifold is the line B1 = (a - 100)/50.

    The "SVM" accepts B1 < 1 (decision 1 - B1), which leaves most of the line feasible.
    """
    (B1,) = voltages_V
    decision = 1.0 - B1
    if decision <= 0:
        return Evaluation(False, decision)
    t = T * 10 ** (B1 - (pitch_nm - 100.0) / 50.0)
    return Evaluation(
        True,
        decision,
        t_meV=t,
        U_meV=[2.0 + pitch_nm / 100, 2.1 + pitch_nm / 100],
        e_meV=[0.0, B1],
        J_meV=4 * t**2 / 3.0,
    )


def study(**kwargs) -> optuna.Study:
    args = {"space": SPACE, "n_trials": 20, "t_target_meV": T, "seed": 0} | kwargs
    return tuning_args.study(synthetic, **args)


def params(s: optuna.Study) -> list[tuple[float, ...]]:
    return [tuple(t.params.values()) for t in s.get_trials(states=(TrialState.COMPLETE,))]


@pytest.fixture(scope="module", params=["penalty", "constraint"])
def reached(request) -> optuna.Study:
    return study(mode=request.param, n_trials=40, tolerance=0.05)


# --- loss ------------------------------------------------------------------------------------


def test_loss_fixed_points():
    assert loss(T, T) == 0.0
    assert loss(-T, T) == 0.0  # only |t| counts
    assert loss(0.0, T) == pytest.approx(math.log10(2))
    assert loss(3 * T, T) == pytest.approx(math.log10(2))
    assert PENALTY == pytest.approx(math.log10(2)) and PENALTY > 0
    np.testing.assert_allclose(loss([0.0, T, 3 * T], T), [PENALTY, 0.0, PENALTY])
    assert relative_error(-0.9 * T, T) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="t_target_meV"):
        loss(1.0, 0.0)


@settings(max_examples=300, deadline=None)
@given(
    t_target=st.floats(1e-4, 1e3),
    ratio=st.floats(0.0, 1e6),
    U_ratio=st.floats(0.0, 1e6),
    sign=st.sampled_from([-1.0, 1.0]),
    decision=st.floats(-1e4, 1e4),
    slope=st.floats(0.0, 10.0),
)
def test_penalty_lies_above_every_accepted_loss(t_target, ratio, U_ratio, sign, decision, slope):
    """The Hubbard loss is capped below PENALTY for any t and U, however far off."""
    ev = Evaluation(True, 1.0, t_meV=sign * ratio * t_target, U_meV=[5.0 * U_ratio, 5.0],
                    e_meV=[0.0, 0.0])
    for targets in (Targets(t_meV=t_target), Targets(t_meV=t_target, U_meV=5.0)):
        f = targets.loss_of(ev)
        assert 0.0 <= f < PENALTY <= penalty(decision, slope)
    # The paper's loss is the uncapped Eq. 5.
    paper = Targets(t_meV=t_target, loss="paper")
    assert paper.loss_of(ev) == pytest.approx(loss(ratio * t_target, t_target))


def test_on_target_means_t_U_and_detuning():
    targets = Targets(t_meV=T, t_tolerance=0.01, U_meV=10.0, U_tolerance=0.02,
                      detuning_tolerance_meV=0.05)
    attrs = {"accepted": True, "t_rel_error": [0.001], "U_rel_error": 0.01, "detuning_meV": 0.01}
    assert engine.hits_target(attrs, targets)
    for key, off in (("t_rel_error", [0.02]), ("U_rel_error", 0.03), ("detuning_meV", 0.5),
                     ("U_rel_error", None), ("accepted", False)):
        assert not engine.hits_target({**attrs, key: off}, targets), key
    # Without a U tolerance, U only ranks: a trial on t and detuning is on target.
    ranking = Targets(t_meV=T, U_meV=10.0, detuning_tolerance_meV=0.05)
    assert engine.hits_target({**attrs, "U_rel_error": 0.5}, ranking) and not ranking.stops
    with pytest.raises(ValueError, match="U_tolerance needs a U target"):
        Targets(t_meV=T, U_tolerance=0.02)
    with pytest.raises(ValueError, match="detuning_tolerance_meV"):
        Targets(t_meV=T, detuning_tolerance_meV=0.0)


def test_a_trial_on_t_but_detuned_does_not_count():
    """synthetic() detunes the dots by |B1|: t on target with |B1| > 0.05 is no hit."""
    s = study(n_trials=40, tolerance=0.05, detuning_tolerance_meV=0.05)
    summary = results.study_summary(s)
    ds = results.study_dataset(s)
    t_only = (ds.accepted == 1) & (ds.t_rel_error.max("bond") <= 0.05)
    assert bool((t_only & (ds.detuning > 0.05)).any())  # such trials occurred...
    assert not bool((ds.meets_targets == 1)[ds.detuning > 0.05].any())  # ...and did not count
    if summary["trials_to_target"] is not None:
        first = summary["trials_to_target"] - 1
        assert float(ds.detuning[first]) <= 0.05 and summary["selected"]["meets_targets"]


# --- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gates": ("B0",), "low_V": (1.0,), "high_V": (1.0,), "pitch_nm": (60, 100)}, "B0"),
        (
            {"gates": ("B0", "B0"), "low_V": (0, 0), "high_V": (1, 1), "pitch_nm": (60, 100)},
            "unique",
        ),
        ({"gates": ("a",), "low_V": (0,), "high_V": (1,), "pitch_nm": (60, 100)}, "'a'"),
        ({"gates": ("B0",), "low_V": (0,), "high_V": (1,), "pitch_nm": (100, 60)}, "pitch"),
        ({"gates": ("B0",), "low_V": (0, 1), "high_V": (1,), "pitch_nm": (60, 100)}, "bounds"),
    ],
)
def test_search_space_rejects_bad_bounds(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SearchSpace(**kwargs)


def test_search_space_check_names_the_bad_value():
    space = SearchSpace.box(
        ("B0", "P0"), voltage_bounds_V=[(-1, 1), (0, 2)], pitch_bounds_nm=(60, 140)
    )
    assert space.names == ("B0", "P0", "a")
    np.testing.assert_array_equal(space.low, [-1, 0, 60])
    with pytest.raises(ValueError, match=r"P0 = 2\.5 V"):
        space.check([0.0, 2.5], 100.0)
    with pytest.raises(ValueError, match="a = 200"):
        space.check([0.0, 1.0], 200.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "soft"}, "mode"),
        ({"sampler": "cmaes"}, "sampler"),
        ({"n_trials": 0}, "n_trials"),
        ({"tolerance": 0.0}, "tolerance"),
        ({"t_target_meV": 0.0}, "t_target_meV"),
        ({"bond": 1}, "bond"),
        ({"threads": 0}, "threads"),
        ({"on_mismatch": "resume"}, "on_mismatch"),
    ],
)
def test_run_study_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        study(**kwargs)


def test_evaluation_contract():
    with pytest.raises(ValueError, match="decision"):
        Evaluation(True, float("nan"))
    with pytest.raises(ValueError, match="t_meV"):
        Evaluation(True, 1.0, t_meV=np.ones((2, 2)))

    def two_hoppings(v, a):
        return Evaluation(True, 1.0, t_meV=[T, T])

    with pytest.raises(ValueError, match="t_meV has 2 values"):
        tuning_args.study(two_hoppings, space=SPACE, n_trials=2, t_target_meV=T)


# --- optimisation ----------------------------------------------------------------------------


def test_study_reaches_tolerance_and_stops(reached):
    summary = results.study_summary(reached)
    assert summary["trials_to_target"] is not None
    assert summary["trials_used"] == summary["trials_to_target"]  # stopped at the first hit
    sel = results.select_trial(reached)
    assert sel.meets_targets
    assert abs(abs(sel.t_meV[0]) / T - 1) <= 0.05
    # the hit lies on the known target manifold
    assert sel.voltages_V[0] == pytest.approx((sel.pitch_nm - 100) / 50, abs=0.05 / math.log(10))


def test_same_seed_repeats_trials():
    a, b = study(seed=3, stop_on_target=False), study(seed=3, stop_on_target=False)
    assert params(a) == params(b)
    assert [t.value for t in a.trials] == [t.value for t in b.trials]
    assert params(study(seed=4, stop_on_target=False)) != params(a)


def test_constraint_mode_records_the_constraint(reached):
    mode = results.study_summary(reached)["mode"]
    for trial in reached.get_trials(states=(TrialState.COMPLETE,)):
        if mode == "constraint":
            assert trial.constraints == {engine.CONSTRAINT_KEY: -trial.user_attrs["decision"]}
        else:
            assert trial.constraints == {}
        if not trial.user_attrs["accepted"]:
            assert trial.value == PENALTY
    assert ("constraint" in results.study_dataset(reached)) == (mode == "constraint")


def test_torch_threads_pinned_and_restored():
    seen = []

    def spy(v, a):
        seen.append(torch.get_num_threads())
        return synthetic(v, a)

    before = torch.get_num_threads()
    tuning_args.study(spy, space=SPACE, n_trials=3, t_target_meV=T, threads=1)
    assert set(seen) == {1}
    assert torch.get_num_threads() == before


@pytest.mark.parametrize("sampler", ["tpe", "random"])
def test_baseline_samplers_run(sampler):
    s = study(sampler=sampler, stop_on_target=False, n_trials=15)
    assert len(params(s)) == len(set(params(s))) == 15


# --- resume and crashes ----------------------------------------------------------------------


def test_resume_runs_only_the_missing_trials(tmp_path):
    path = tmp_path / "sub" / "study.db"
    first = study(storage=path, n_trials=5, stop_on_target=False)
    head = params(first)
    assert path.exists()
    resumed = study(storage=f"sqlite:///{path}", n_trials=12, stop_on_target=False)
    p = params(resumed)
    assert len(p) == 12 and len(set(p)) == 12  # none repeated (start-up points included)
    assert p[:5] == head
    # the resumed continuation is deterministic for the interruption point
    again = optuna.storages.InMemoryStorage()
    study(storage=again, n_trials=5, stop_on_target=False)
    assert params(study(storage=again, n_trials=12, stop_on_target=False)) == p
    # a finished study runs nothing more
    assert len(study(storage=path, n_trials=12, stop_on_target=False).trials) == 12


def test_exception_in_objective_then_resume():
    storage = optuna.storages.InMemoryStorage()
    calls = []

    def flaky(v, a):
        calls.append(1)
        if len(calls) == 4:
            raise RuntimeError("solver blew up")
        return synthetic(v, a)

    with pytest.raises(RuntimeError, match="blew up"):
        tuning_args.study(
            flaky, space=SPACE, n_trials=12, t_target_meV=T, storage=storage, stop_on_target=False
        )
    s = study(storage=storage, n_trials=12, stop_on_target=False)
    assert len(s.get_trials(states=(TrialState.FAIL,))) == 1
    assert len(params(s)) == len(set(params(s))) == 12
    assert results.study_summary(s)["trials_failed"] == 1


def test_trial_left_running_is_failed_on_resume(tmp_path):
    path = tmp_path / "killed.db"
    study(storage=path, n_trials=5, stop_on_target=False)
    killed = optuna.load_study(study_name="bo", storage=f"sqlite:///{path}")
    killed.ask().suggest_float("B1", -2, 2)  # a process died inside this trial
    s = study(storage=path, n_trials=10, stop_on_target=False)
    states = [t.state for t in s.trials]
    assert states.count(TrialState.RUNNING) == 0
    assert states.count(TrialState.FAIL) == 1
    assert states[5] == TrialState.FAIL
    assert len(params(s)) == 10


def test_resume_refuses_other_settings():
    storage = optuna.storages.InMemoryStorage()
    study(storage=storage, n_trials=3, stop_on_target=False)
    with pytest.raises(ValueError, match="t_target_meV"):
        study(storage=storage, n_trials=5, t_target_meV=0.5)
    with pytest.raises(ValueError, match="mode"):
        study(storage=storage, n_trials=5, mode="constraint")
    with pytest.raises(ValueError, match=r"penalty_slope: 0\.0 -> 0\.5.*delete the study"):
        study(storage=storage, n_trials=5, penalty_slope=0.5)


def test_resume_refusal_names_the_file_to_delete(tmp_path):
    path = tmp_path / "s.db"
    study(storage=path, n_trials=2, stop_on_target=False)
    before = path.stat().st_mtime_ns
    with pytest.raises(ValueError, match=rf"space\.high_V: .*delete {path} \(the study's SQLite"):
        study(storage=path, n_trials=3, space=SearchSpace.box(
            ("B1",), voltage_bounds_V=(-2.0, 1.0), pitch_bounds_nm=(60.0, 140.0)))
    assert path.stat().st_mtime_ns == before  # refused before writing


INPUTS = {"files": {"unit": "ab" * 32}, "digest": "0" * 64}


def test_set_aside_renames_a_sqlite_file_and_starts_afresh(tmp_path, caplog):
    path = tmp_path / "s.db"
    study(storage=path, n_trials=3, stop_on_target=False, inputs=INPUTS)
    other = INPUTS | {"files": {"unit": "cd" * 32}}
    with pytest.raises(ValueError, match=r"inputs\.files\.unit: \"abab"):
        study(storage=path, n_trials=4, stop_on_target=False, inputs=other)
    # the same inputs resume: the trial count continues
    assert len(study(storage=path, n_trials=4, stop_on_target=False, inputs=INPUTS).trials) == 4
    with caplog.at_level("WARNING", logger="qdlib.tuning.engine"):
        fresh = study(storage=path, n_trials=2, stop_on_target=False, inputs=other,
                      on_mismatch="set_aside")
    assert len(fresh.trials) == 2
    assert engine.stored_settings(fresh)["inputs"] == other
    (stale,) = tmp_path.glob("s.db.stale-*")
    assert "inputs.files.unit" in caplog.text and stale.name in caplog.text
    old = optuna.load_study(study_name="bo", storage=f"sqlite:///{stale}")
    assert len(old.trials) == 4 and engine.stored_settings(old)["inputs"] == INPUTS


def test_set_aside_in_another_storage_renames_the_study():
    storage = optuna.storages.InMemoryStorage()
    study(storage=storage, n_trials=3, stop_on_target=False)
    fresh = study(storage=storage, n_trials=2, stop_on_target=False, mode="constraint",
                  on_mismatch="set_aside")
    assert len(fresh.trials) == 2
    names = sorted(s.study_name for s in storage.get_all_studies())
    assert names[0] == "bo" and names[1].startswith("bo.stale-")
    assert len(optuna.load_study(study_name=names[1], storage=storage).trials) == 3


def test_old_databases_without_inputs_resume_without_inputs(tmp_path):
    path = tmp_path / "old.db"
    s = study(storage=path, n_trials=2, stop_on_target=False)
    settings = engine.stored_settings(s)
    del settings["inputs"]  # as stored before the inputs were recorded
    s.set_user_attr(engine._SETTINGS_ATTR, settings)
    assert len(study(storage=path, n_trials=3, stop_on_target=False).trials) == 3
    with pytest.raises(ValueError, match="inputs: null -> "):
        study(storage=path, n_trials=3, stop_on_target=False, inputs=INPUTS)


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("foo://bar", "foo://bar: Can't load plugin"),
        ("postgresql://nobody:secret@127.0.0.1:1/x", r"postgresql://nobody:\*\*\*@127"),
    ],
)
def test_a_storage_that_cannot_be_opened_is_named(url, match):
    with pytest.raises(storage.StorageError, match=match) as err:
        study(storage=url, n_trials=2)
    assert "secret" not in str(err.value)


def test_a_table_creation_race_is_retried_and_other_errors_are_not(monkeypatch):
    """Two workers creating Optuna's tables at once (optuna/optuna#1092): the loser's
    PostgreSQL error is retried, so it opens the tables the winner made."""
    calls = []

    def racing(url, **kwargs):
        calls.append(url)
        if len(calls) == 1:
            raise RuntimeError('(psycopg.errors.UniqueViolation) duplicate key value violates '
                               'unique constraint "pg_type_typname_nsp_index"')
        return "opened"

    monkeypatch.setattr(storage.time, "sleep", lambda s: None)
    monkeypatch.setattr(optuna.storages, "RDBStorage", racing)
    assert engine.open_storage("postgresql://u@h/db") == "opened" and len(calls) == 2
    calls.clear()

    def refused(url, **kwargs):
        calls.append(url)
        raise RuntimeError("connection refused")

    monkeypatch.setattr(optuna.storages, "RDBStorage", refused)
    with pytest.raises(storage.StorageError, match="connection refused"):
        engine.open_storage("postgresql://u@h/db")
    assert len(calls) == 1
    calls.clear()

    def always_racing(url, **kwargs):  # a schema that never settles: reported, not looped
        calls.append(url)
        raise RuntimeError('relation "studies" already exists')

    monkeypatch.setattr(optuna.storages, "RDBStorage", always_racing)
    with pytest.raises(storage.StorageError, match="already exists"):
        engine.open_storage("postgresql://u@h/db")
    assert len(calls) == storage._CREATE_ATTEMPTS


# --- selection and export --------------------------------------------------------------------


def test_selection_prefers_the_U_target():
    # The same random points twice: with a U target (it only ranks: no U tolerance) and without.
    args = {"n_trials": 40, "tolerance": 0.6, "stop_on_target": False, "sampler": "random"}
    U_target = 3.0
    s, ranked = study(**args), study(U_target_meV=U_target, **args)
    table = results.trial_table(ranked)
    np.testing.assert_array_equal(table.voltages_V, results.trial_table(s).voltages_V)
    sel = results.select_trial(ranked)
    within = table.accepted & (np.abs(np.abs(table.t_meV[:, 0]) / T - 1) <= 0.6)
    assert within.sum() >= 2
    U_err = np.max(np.abs(table.U_meV / U_target - 1), axis=1)
    assert sel.meets_targets
    assert sel.U_rel_error == pytest.approx(U_err[within].min())
    closest_t = results.select_trial(s)  # without a U target: closest in t
    assert closest_t.t_rel_error[0] == pytest.approx(
        np.abs(np.abs(table.t_meV[within, 0]) / T - 1).min()
    )


def test_selection_falls_back_to_best_loss():
    s = study(n_trials=10, tolerance=1e-9, stop_on_target=False, sampler="random")
    sel = results.select_trial(s)
    assert not sel.meets_targets
    assert sel.loss == min(t.value for t in s.trials)


def test_dataset_contract(reached):
    ds = results.study_dataset(reached)
    n = len(params(reached))
    assert dict(ds.sizes) == {"trial": n, "gate": 1, "bond": 1, "dot": 2}
    assert missing_attributes(ds) == []
    assert ds["voltage"].attrs["units"] == "V" and ds["pitch"].attrs["units"] == "nm"
    assert ds["t"].attrs["units"] == "meV" and ds["wall_time"].attrs["units"] == "s"
    assert list(ds["gate"].values) == ["B1"]
    trials = reached.get_trials(states=(TrialState.COMPLETE,))
    np.testing.assert_array_equal(ds["voltage"].values[:, 0], [t.params["B1"] for t in trials])
    np.testing.assert_array_equal(ds["loss"].values, [t.value for t in trials])
    assert int(ds["meets_targets"].values[-1]) == 1
    assert ds.attrs["selected_trial"] == results.select_trial(reached).number


def test_summary_fields(reached):
    summary = results.study_summary(reached)
    json.dumps(summary, allow_nan=False)
    assert {
        "mode",
        "seed",
        "sampler",
        "tolerance",
        "t_target_meV",
        "trials_used",
        "trials_to_target",
        "trials_failed",
        "accepted_fraction",
        "selected",
    } <= set(summary)
    sel = summary["selected"]
    assert set(sel["voltages_V"]) == {"B1"}
    assert {"pitch_nm", "t_meV", "U_meV", "t_rel_error", "U_rel_error", "meets_targets"} <= set(
        sel
    )
    assert summary["seed"] == 0 and summary["sampler"] == "gp"


def test_initial_points_run_first_and_only_once(tmp_path):
    points = [{"B1": 0.5, "a": 120.0}, {"B1": -0.25, "a": 80.0}]
    path = tmp_path / "warm.db"
    first = study(storage=path, n_trials=4, stop_on_target=False, initial_points=points)
    assert params(first)[:2] == [(0.5, 120.0), (-0.25, 80.0)]
    resumed = study(storage=path, n_trials=7, stop_on_target=False, initial_points=points)
    p = params(resumed)
    assert len(p) == 7 and p.count((0.5, 120.0)) == 1  # not enqueued again on resume


@pytest.mark.parametrize(
    "point, match",
    [({"B1": 0.5}, "keys"), ({"B1": 0.5, "a": 120.0, "B2": 0.0}, "keys"),
     ({"B1": 5.0, "a": 120.0}, "B1 = 5.0 V not in")],
)
def test_initial_points_outside_the_space_are_refused(tmp_path, point, match):
    with pytest.raises(ValueError, match=match):
        study(storage=tmp_path / "bad.db", n_trials=2, initial_points=[point])


def test_penalty_slope_rises_away_from_the_svm_boundary():
    def rejected(decision):
        def evaluate(voltages_V, pitch_nm):
            return Evaluation(False, decision)

        return evaluate

    values = []
    for decision in (-0.1, -1.0, -5.0):
        s = tuning_args.study(
            rejected(decision),
            space=SPACE,
            n_trials=1,
            t_target_meV=T,
            penalty_slope=0.5,
            stop_on_target=False,
        )
        values.append(s.trials[0].value)
    assert values[0] > PENALTY  # above every physical loss
    assert values[0] < values[1] < values[2]
    # logarithmic, not saturating: equal steps per e-fold of |decision|, so the far box slopes
    steps = np.diff([PENALTY, *values]) / np.diff(np.log1p([0.0, 0.1, 1.0, 5.0]))
    np.testing.assert_allclose(steps, 0.5 * PENALTY, rtol=1e-12)
    flat = tuning_args.study(rejected(-5.0), space=SPACE, n_trials=1, t_target_meV=T)
    assert flat.trials[0].value == PENALTY  # slope 0: the (corrected) constant
    with pytest.raises(ValueError, match="penalty_slope"):
        tuning_args.study(rejected(-1.0), space=SPACE, n_trials=1, t_target_meV=T, penalty_slope=-1)


def test_studies_table_pools_seeds_with_censoring():
    def summary(name, seed, hit, error, mode="penalty", used=200):
        return {"study_name": f"{name}-{mode}-s{seed}", "sampler": "gp", "mode": mode,
                "seed": seed, "trials_to_target": hit, "trials_used": hit or used,
                "tolerance": 0.01, "selected": {"t_rel_error": [error, None]}}

    rows = results.studies_table([
        summary("model", 2, None, 0.05), summary("model", 0, 40, 0.004),
        summary("model", 1, 120, 0.009), summary("model", 0, None, 0.2, mode="constraint"),
    ])
    assert [(r["study"], r["mode"]) for r in rows] == [("model", "penalty"),
                                                      ("model", "constraint")]
    pen, con = rows
    assert pen["seeds"] == [0, 1, 2] and pen["trials"] == [40, 120, None]
    assert pen["reached"] == 2 and pen["median_trials"] == 120
    assert pen["median_error"] == 0.009 and pen["max_error"] == 0.05
    # one seed of one: the median seed never reached, so there is no median
    assert con["reached"] == 0 and con["median_trials"] is None and con["min_error"] == 0.2
    two = results.studies_table([summary("m", 0, 50, 0.0), summary("m", 1, None, 0.3)])[0]
    assert two["median_trials"] == 50  # half the seeds by 50; no censored count averaged in
    assert results.median_trials([None, 30, None]) is None
    assert results.median_trials([None, 30, 10, None]) == 30
    assert results.median_trials([]) is None
