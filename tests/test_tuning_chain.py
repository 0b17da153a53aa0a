"""Iterative chain optimisation (paper Fig. 7) on a synthetic N-dot chain."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import optuna
import pytest
import tuning_args

from qdlib.io import missing_attributes
from qdlib.layouts.shapes import model_gate_names
from qdlib.tuning import chain, chain_results, results, space
from qdlib.tuning.refine import Refinement

optuna.logging.set_verbosity(optuna.logging.ERROR)  # GP "converged" notes on flat steps

T = 0.1  # target of every bond (meV)
PITCH = (60.0, 160.0)
SEED = 1


def classify(window_V: np.ndarray, pitch_nm: float) -> float:
    """Synthetic two-dot SVM: both plungers above their neighbouring barriers, 1 V slack."""
    B0, P0, B1, P1, B2 = window_V
    return 1.0 + min(P0 - B0, P0 - B1, P1 - B1, P1 - B2)


def chain_evaluate(voltages_V: np.ndarray, pitch_nm: np.ndarray,
                   n_dots: int | None = None) -> chain.ChainEvaluation:
    """log10(t_j/T) = B_{j+1}/2 + 0.3 (P_j + P_{j+1}) - (a_j - 100)/40 + crosstalk.

    The next-but-one plungers leak into each bond (0.02 a volt), so a later step moves the
    earlier hoppings a little, as the paper's 25 % variation of t_0 in step 1. Bonds of the
    first ``n_dots`` dots (default all).
    """
    n_dots = len(pitch_nm) + 1 if n_dots is None else n_dots
    P, B = voltages_V[1::2], voltages_V[0::2]
    t = np.empty(n_dots - 1)
    for j, a in enumerate(pitch_nm[: n_dots - 1]):
        x = 0.5 * B[j + 1] + 0.3 * (P[j] + P[j + 1]) - (a - 100.0) / 40.0
        x += 0.02 * sum(P[i] for i in (j - 1, j + 2) if 0 <= i < len(P))
        t[j] = T * 10**x
    return chain.ChainEvaluation(t_meV=t, U_meV=np.full(n_dots, 3.0), e_meV=P[:n_dots].copy(),
                                 J_meV=4 * t**2 / 3.0)


@dataclass
class Spy:
    windows: list[tuple[np.ndarray, float]] = field(default_factory=list)
    chains: list[tuple[np.ndarray, np.ndarray, int]] = field(default_factory=list)

    def classify(self, window_V, pitch_nm):
        self.windows.append((np.array(window_V), pitch_nm))
        return classify(window_V, pitch_nm)

    def chain_evaluate(self, voltages_V, pitch_nm, n_dots):
        self.chains.append((np.array(voltages_V), np.array(pitch_nm), n_dots))
        return chain_evaluate(voltages_V, pitch_nm, n_dots)


def run(n_dots: int, spy: Spy | None = None, **kwargs) -> chain.ChainResult:
    spy = spy or Spy()
    args = {"n_dots": n_dots, "n_trials": 30, "t_target_meV": T, "pitch_bounds_nm": PITCH,
            "seed": SEED} | kwargs
    return tuning_args.chain(spy.classify, spy.chain_evaluate, **args)


@pytest.fixture(scope="module")
def three() -> tuple[chain.ChainResult, Spy]:
    spy = Spy()
    return run(3, spy), spy


def test_step_layout():
    assert chain.free_gates(0) == (0, 1, 2, 3, 4)
    assert chain.free_gates(1) == (5, 6)  # P2, B3
    assert chain.free_gates(2) == (7, 8)  # P3, B4
    assert chain.window(1) == slice(2, 7)
    assert [chain.classified_windows(k) for k in range(4)] == [(0,), (1,), (2,), (3,)]
    with pytest.raises(ValueError, match="step"):
        chain.free_gates(-1)


def test_frozen_parameters_stay_frozen(three):
    result, _ = three
    step0, step1 = result.steps
    ds = chain_results.chain_dataset(result)
    n1 = int(ds["n_trials"].sel(step=1))
    V1 = ds["voltage"].sel(step=1).values[:n1]
    A1 = ds["pitch"].sel(step=1).values[:n1]
    np.testing.assert_array_equal(V1[:, :5], np.broadcast_to(step0.voltages_V[:5], (n1, 5)))
    np.testing.assert_array_equal(A1[:, 0], step0.pitch_nm[0])
    assert np.ptp(V1[:, 5:], axis=0).min() > 0  # the free gates did move
    assert list(ds["free"].sel(step=1).values) == [0, 0, 0, 0, 0, 1, 1]
    np.testing.assert_array_equal(step1.start_voltages_V[:5], step0.voltages_V[:5])


def test_svm_sees_the_right_windows(three):
    result, spy = three
    tables = [results.trial_table(s.study) for s in result.steps]
    n0, n1 = len(tables[0]), len(tables[1])
    assert len(spy.windows) == n0 + n1  # one classified window a trial
    pick0 = result.steps[0]
    for (w, a), v, pitch in zip(spy.windows[:n0], tables[0].voltages_V, tables[0].pitch_nm,
                                strict=True):
        np.testing.assert_array_equal(w, v)  # B0 P0 B1 P1 B2
        assert a == pitch
    for (w, a), v, pitch in zip(spy.windows[n0:], tables[1].voltages_V, tables[1].pitch_nm,
                                strict=True):
        np.testing.assert_array_equal(w[:3], pick0.voltages_V[2:5])  # frozen B1 P1 B2
        np.testing.assert_array_equal(w[3:], v)  # free P2 B3
        assert a == pitch  # a_1


def test_every_bond_so_far_recomputed_in_every_trial(three):
    result, spy = three
    n0 = int(results.trial_table(result.steps[0].study).accepted.sum())
    step0, step1 = spy.chains[:n0], spy.chains[n0:]
    assert step0 and all(n == 2 for _, _, n in step0)  # step 0: the first two dots
    assert step1 and all(V.shape == (7,) and A.shape == (2,) and n == 3 for V, A, n in step1)
    t0 = [chain_evaluate(V, A).t_meV[0] for V, A, _ in step1]
    assert np.ptp(t0) > 0  # the step-1 gates move t_0 too
    ds = chain_results.chain_dataset(result)
    accepted = ds["accepted"].sel(step=1).values == 1
    np.testing.assert_allclose(ds["t"].sel(step=1, bond=0).values[accepted], t0)
    accepted0 = ds["accepted"].sel(step=0).values == 1
    assert np.all(np.isfinite(ds["t"].sel(step=0, bond=0).values[accepted0]))
    assert np.all(np.isnan(ds["t"].sel(step=0, bond=1).values))  # dot 2 not in the model yet


def test_final_pick_meets_every_bond(three):
    result, _ = three
    assert result.within_tolerance
    t = chain_evaluate(result.voltages_V, result.pitch_nm).t_meV
    assert np.all(np.abs(t / T - 1) <= 0.1)
    np.testing.assert_allclose(result.steps[-1].selection.t_meV, t)


def test_dataset_and_summary(three):
    result, _ = three
    ds = chain_results.chain_dataset(result)
    n_trial = max(len(results.trial_table(s.study)) for s in result.steps)
    assert dict(ds.sizes) == {"step": 2, "trial": n_trial, "gate": 7, "bond": 2, "dot": 3}
    assert missing_attributes(ds) == []
    assert list(ds["gate"].values) == ["B0", "P0", "B1", "P1", "B2", "P2", "B3"]
    np.testing.assert_array_equal(ds["final_voltage"].values, result.voltages_V)
    summary = chain_results.chain_summary(result)
    json.dumps(summary, allow_nan=False)
    assert summary["within_tolerance"] and summary["n_dots"] == 3
    assert [s["free_gates"] for s in summary["steps"]] == [["B0", "P0", "B1", "P1", "B2"],
                                                           ["P2", "B3"]]
    assert set(summary["voltages_V"]) == set(result.gates)


def test_a_chain_at_a_fixed_pitch_never_varies_it():
    result = run(3, pitch_bounds_nm=(100.0, 100.0), n_trials=40, refine=Refinement())
    for step in result.steps:
        assert all("a" not in t.params for t in step.study.trials)
    np.testing.assert_array_equal(result.pitch_nm, [100.0, 100.0])
    assert result.within_tolerance  # Newton on the voltages alone puts both bonds on target
    ds = chain_results.chain_dataset(result)
    assert np.all(ds["final_pitch"].values == 100.0)


def test_four_dots():
    result = run(4)
    assert len(result.steps) == 3 and result.within_tolerance
    t = chain_evaluate(result.voltages_V, result.pitch_nm).t_meV
    assert np.all(np.abs(t / T - 1) <= 0.1)
    assert chain_results.chain_dataset(result).sizes["gate"] == 9


def test_newton_refinement_tightens_every_step_of_a_chain():
    """At 0.5 % on every bond the sampler alone runs out of trials; with the refinement each
    step's Newton trials (on every bond so far, the earlier ones moved by crosstalk) land."""
    tight = {"n_trials": 30, "tolerance": 0.005}
    plain = run(4, **tight)
    refined = run(4, refine=Refinement(), **tight)
    assert not plain.within_tolerance
    assert refined.within_tolerance
    t = chain_evaluate(refined.voltages_V, refined.pitch_nm).t_meV
    assert np.all(np.abs(t / T - 1) <= 0.005)
    for step in refined.steps:
        pick = step.study.trials[step.selection.number]
        assert step.selection.meets_targets and "newton_from" in pick.user_attrs


def test_two_dots_is_one_study():
    result = run(2, n_trials=15)
    assert len(result.steps) == 1 and result.steps[0].free == (0, 1, 2, 3, 4)
    assert chain_results.chain_dataset(result).sizes["bond"] == 1


def test_resumed_chain_replays_its_picks(tmp_path):
    path = tmp_path / "chain.db"
    first = run(3, storage=path)
    again = run(3, storage=path)
    np.testing.assert_array_equal(again.voltages_V, first.voltages_V)
    assert [len(s.study.trials) for s in again.steps] == [len(s.study.trials) for s in first.steps]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_dots": 1}, "n_dots"),
        ({"t_target_meV": [T, T, T]}, "t_target_meV"),
        ({"start_voltages_V": [0, 0, 0, 0, 0, 3.0, 0]}, r"gate P2 = 3\.0 V"),
        ({"pitch_bounds_nm": (100, 60)}, "pitch_bounds_nm"),
        ({"voltage_bounds_V": np.zeros((3, 2))}, "voltage_bounds_V"),
    ],
)
def test_rejects_bad_arguments(kwargs, match):
    args = {"n_dots": 3} | kwargs
    with pytest.raises(ValueError, match=match):
        run(**args)


def test_initial_points_start_each_step_from_the_chain_so_far():
    calls = []

    def start(step, voltages_V, pitch_nm):
        calls.append((step, voltages_V.copy(), pitch_nm.copy()))
        plunger = float(voltages_V[2 * step + 1])  # the new plunger copies P_k
        voltages_V[:] = 99.0  # a copy: the chain must not see this
        if step == 0:
            return [{"B0": -1.0, "P0": 1.5, "B1": 0.2, "P1": 1.5, "B2": -1.0, space.PITCH: 100.0}]
        return [{f"P{step + 1}": plunger, f"B{step + 2}": -1.0,
                 space.PITCH: float(pitch_nm[step - 1])}]

    result = run(3, n_trials=6, initial_points=start, stop_on_target=False)
    assert [c[0] for c in calls] == [0, 1]
    np.testing.assert_array_equal(calls[0][1], 0.0)  # centres of the voltage bounds
    np.testing.assert_array_equal(calls[1][1], result.steps[0].voltages_V)
    np.testing.assert_array_equal(calls[1][2], result.steps[0].pitch_nm)
    first = [s.study.trials[0] for s in result.steps]
    assert first[0].params == {"B0": -1.0, "P0": 1.5, "B1": 0.2, "P1": 1.5, "B2": -1.0,
                               space.PITCH: 100.0}
    assert set(first[1].params) == {"P2", "B3", space.PITCH}
    assert first[1].params["B3"] == -1.0
    assert first[1].params["P2"] == result.steps[0].voltages_V[3]
    assert first[1].params[space.PITCH] == result.steps[0].pitch_nm[0]


def test_uniform_barriers_tie_each_new_outer_barrier_to_the_inner_one():
    spy = Spy()
    result = run(4, spy, uniform_barriers=True)
    assert [s.free for s in result.steps] == [(0, 1, 2, 3), (5,), (7, 8)]
    assert [s.tied for s in result.steps] == [((4, 2),), ((6, 4),), ()]
    V = result.voltages_V
    assert V[4] == V[2] and V[6] == V[4]  # B2 = B1, B3 = B2: every inner barrier alike
    assert V[8] != V[6]  # the chain's end barrier is tuned in the last step
    for window, _ in spy.windows:  # the SVM saw the tie in every window of steps 0 and 1
        assert window.shape == (5,)
    for V_trial, _, n in spy.chains:
        if n < 4:
            assert V_trial[2 * n] == V_trial[2 * n - 2]
    ds = chain_results.chain_dataset(result)
    step0 = ds["voltage"].sel(step=0).values[: len(results.trial_table(result.steps[0].study))]
    np.testing.assert_array_equal(step0[:, 4], step0[:, 2])
    summary = chain_results.chain_summary(result)
    assert summary["steps"][0]["tied_gates"] == {"B2": "B1"}
    assert summary["steps"][0]["free_gates"] == ["B0", "P0", "B1", "P1"]
    # the synthetic t_j depends on B_{j+1}: with the ties every bond so far is recomputed
    t = chain_evaluate(result.voltages_V, result.pitch_nm).t_meV
    np.testing.assert_allclose(result.steps[-1].selection.t_meV, t)


def test_mirror_start_builds_the_whole_chain_from_step_0():
    spy = Spy()
    result = run(3, spy, uniform_barriers=True, mirror_start=True)
    step0, step1 = result.steps
    assert step0.tied == ((4, 2), (5, 1), (6, 0))  # B2 = B1, then P2 = P0, B3 = B0
    assert step0.tied_pitch == ((1, 0),) and step0.n_model_dots == 3
    n0 = len(results.trial_table(step0.study))
    accepted0 = int(results.trial_table(step0.study).accepted.sum())
    for V, A, n in spy.chains[:accepted0]:
        assert n == 3  # the mirrored dot 2 is in the model from step 0
        np.testing.assert_array_equal(V[[4, 5, 6]], V[[2, 1, 0]])
        assert A[1] == A[0]
    # step 1 starts where step 0 left the chain: its mirror image of bond 0
    np.testing.assert_array_equal(step1.start_voltages_V[[5, 6]], step0.voltages_V[[1, 0]])
    assert step1.start_pitch_nm[1] == step0.pitch_nm[0]
    assert step1.tied == () and step1.n_model_dots == 3
    ds = chain_results.chain_dataset(result)
    v0 = ds["voltage"].sel(step=0).values[:n0]
    np.testing.assert_array_equal(v0[:, [4, 5, 6]], v0[:, [2, 1, 0]])
    p0 = ds["pitch"].sel(step=0).values[:n0]
    np.testing.assert_array_equal(p0[:, 1], p0[:, 0])
    # the synthetic chain is not mirror-symmetric (t_j depends on B_{j+1}), so step 0's t_1
    # is computed but not targeted: it never enters the loss or the stop
    t1 = ds["t"].sel(step=0, bond=1).values[:n0]
    assert np.isfinite(t1[ds["accepted"].sel(step=0).values[:n0] == 1]).all()


def test_mirror_for_longer_chains_stops_at_the_first_gate():
    gates, pitches, n_model = chain._mirror(0, 5)  # B0 P0 B1 P1 B2 | P2 B3 P3 B4 P4 B5
    assert gates == ((5, 1), (6, 0)) and pitches == ((1, 0),) and n_model == 3
    gates, pitches, n_model = chain._mirror(1, 5)  # about P2 (gate 5)
    assert gates == ((7, 3), (8, 2), (9, 1), (10, 0)) and pitches == ((2, 1), (3, 0))
    assert n_model == 5
    assert chain._mirror(3, 5) == ((), (), 5)  # the last step: nothing left to mirror


def _off_target_starts(step, voltages_V, pitch_nm):
    """Every step's one trial: its free barriers at +0.5 V, a = 100 nm: each bond's t a
    factor 10^0.25 = 1.8 above target (the synthetic t is on target at 0 V, 100 nm)."""
    free = chain.free_gates(step)
    names = model_gate_names(3)
    return [{names[i]: (0.5 if i % 2 == 0 else 0.0) for i in free} | {space.PITCH: 100.0}]


def test_polish_puts_every_bond_on_target_when_the_last_step_misses():
    """One trial a step (the off-target start) leaves both bonds 80 % above target; the polish
    frees every barrier and the last pitch, and its Newton trials land on both bonds."""
    kwargs = {"n_trials": 1, "initial_points": _off_target_starts, "tolerance": 0.01,
              "refine": Refinement()}
    plain = run(3, **kwargs)
    assert not plain.within_tolerance and len(plain.steps) == 2
    result = run(3, polish_trials=12, **kwargs)
    *bond_steps, polish = result.steps
    assert [s.polish for s in result.steps] == [False, False, True]
    for mine, theirs in zip(bond_steps, plain.steps, strict=True):  # the same steps first
        np.testing.assert_array_equal(mine.voltages_V, theirs.voltages_V)
    assert polish.free == (0, 2, 4, 5, 6) and polish.pitch_bond == 1  # B0 B1 B2 P2 B3, a_1
    assert polish.study.study_name == "chain.polish"
    last = bond_steps[-1]
    names = ("B0", "B1", "B2", "P2", "B3")
    start = {g: float(last.voltages_V[i]) for g, i in zip(names, polish.free, strict=True)}
    assert polish.study.trials[0].params == start | {space.PITCH: float(last.pitch_nm[1])}
    assert result.within_tolerance
    t = chain_evaluate(result.voltages_V, result.pitch_nm).t_meV
    assert np.all(np.abs(t / T - 1) <= 0.01)
    assert result.pitch_nm[0] == bond_steps[-1].pitch_nm[0]  # a_0 stays
    pick = polish.study.trials[polish.selection.number]
    assert "newton_from" in pick.user_attrs
    assert len(polish.study.trials) < 12
    ds = chain_results.chain_dataset(result)
    assert ds["polish"].values.tolist() == [0, 0, 1]
    assert int(ds["selected_within_tolerance"].sel(step=2)) == 1
    n = int(ds["n_trials"].sel(step=2))
    np.testing.assert_array_equal(ds["pitch"].sel(step=2, bond=0).values[:n],
                                  bond_steps[-1].pitch_nm[0])
    summary = chain_results.chain_summary(result)
    assert summary["steps"][-1]["polish"] and summary["within_tolerance"]
    assert summary["steps"][-1]["free_gates"] == ["B0", "B1", "B2", "P2", "B3"]


def test_no_polish_when_the_last_step_hits_or_is_out_of_reach_and_none_without_newton():
    result = run(3, polish_trials=12, refine=Refinement())
    assert result.within_tolerance and not any(s.polish for s in result.steps)
    far = {"n_trials": 1, "tolerance": 0.01, "refine": Refinement(), "polish_trials": 12}

    def starts(step, voltages_V, pitch_nm):  # t a factor 10^1.25 above target: outside x10
        return [p | {space.PITCH: 60.0} for p in _off_target_starts(step, voltages_V, pitch_nm)]

    missed = run(3, initial_points=starts, **far)
    assert not missed.within_tolerance and len(missed.steps) == 2
    wide = run(3, initial_points=starts, **far | {"refine": Refinement(basin=1000.0)})
    assert wide.steps[-1].polish  # a user's wider basin is kept
    two = run(2, initial_points=_off_target_starts, **far)
    assert not two.within_tolerance and len(two.steps) == 1  # one bond: no polish
    with pytest.raises(ValueError, match="polish_trials needs refine"):
        run(3, polish_trials=5)
    with pytest.raises(ValueError, match="polish_trials must be"):
        run(3, polish_trials=-1, refine=Refinement())
