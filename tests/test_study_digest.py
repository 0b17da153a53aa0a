"""A study records the physics it ran on and never resumes on other physics.

Tiny real inputs (synthetic unit potentials, a 5-gate design record, a fitted SVM, a training
set) are written once; every study here runs a few random-sampler trials with the Fourier
Coulomb integral, so a test takes seconds.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np
import optuna
import pytest
import xarray as xr
from test_hubbard import unit_chain

from qdlib import io
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.states.svm import VoltageFilter, save_model
from qdlib.tuning import engine
from qdlib.tuning.settings import BOSettings, StudySpec
from qdlib.tuning.studies import (
    StudyContext,
    StudyInputs,
    file_digests,
    inputs_digest,
    provenance_differences,
    study_provenance,
    tune_study,
)

optuna.logging.set_verbosity(optuna.logging.WARNING)

GATES = ("B0", "P0", "B1", "P1", "B2")
PITCH = 70.0
HUBBARD = HubbardSettings(coulomb="fourier", margin_nm=80.0)
STUDY = {"design": "model", "t_target_meV": 0.5, "U_target_meV": None, "sampler": "random",
         "n_trials": 2, "modes": ["penalty"], "seeds": [0], "tolerance": None,
         "U_tolerance": None, "detuning_tolerance_meV": None}
BO = {"n_trials": 2, "n_startup_trials": 2, "pitch_bounds_nm": [95.0, 115.0], "tolerance": 0.01,
      "warm_start_trials": 1, "warm_start_fraction": 1.0, "penalty_slope": 0.5, "storage": None,
      "loss": "hubbard", "equalise_tol_meV": 1e-3, "refine": None, "heartbeat_s": 60,
      "pitch_method": "translation"}  # the synthetic inputs are one geometry


def write_tiny_inputs(folder: Path) -> dict[str, Path]:
    """The four files a two-dot study reads, under ``folder`` (a design's results folder)."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        "unit": folder / "unit_potentials.nc",
        "design": folder / "design.nc",
        "svm_model": folder / "svm.joblib",
        "trainset": folder / "trainset.nc",
    }
    unit_chain(PITCH, 2).to_netcdf(files["unit"])
    xr.Dataset(
        {
            "window_gate": (("window",), list(GATES)),
            "fixed_voltage": (("gate",), np.full(len(GATES), np.nan)),
            "nominal_pitch": ((), PITCH),
            "dot_centre_nm": (("dot", "xy"), [[-PITCH / 2, 0.0], [PITCH / 2, 0.0]]),
        },
        coords={"gate": list(GATES)},
    ).to_netcdf(files["design"])
    rng = np.random.default_rng(0)
    V = rng.uniform(-0.1, 0.2, size=(60, len(GATES)))
    accepted = ((V[:, 1] > V[:, 2]) & (V[:, 3] > V[:, 2])).astype(int)
    model = VoltageFilter(C_grid=(10.0,), gamma_grid=(0.3,), class_weight_grid=(None,))
    save_model(model.fit(V, accepted, gates=list(GATES)), files["svm_model"])
    xr.Dataset(
        {
            "voltage": (("sample", "gate"), V),
            "label_strict": (("sample",), accepted),
            "label_paper": (("sample",), accepted),
            "well_minimum": (("sample", "dot"), np.zeros((len(V), 2))),
            "saddle": (("sample", "pair"), rng.uniform(1, 2, size=(len(V), 1))),
        },
        coords={"gate": list(GATES)},
    ).to_netcdf(files["trainset"])
    return files


def touch_data(path: Path) -> None:
    """Rewrite a unit-potential file with one value changed by 1e-12 V/V (other bytes)."""
    ds = io.load(path)
    ds["phi"].values[0, 0, 0] += 1e-12
    path.unlink()
    ds.to_netcdf(path)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict[str, Path]:
    return write_tiny_inputs(tmp_path_factory.mktemp("inputs") / "model")


def tune(files, storage, *, hubbard=HUBBARD, n_trials=2, on_mismatch="raise"):
    spec = StudySpec.from_config("tiny", STUDY | {"n_trials": n_trials})
    context = StudyContext(bounds_V=(-1.0, 2.0), hubbard=hubbard, material=Material(),
                           storage=storage, label="strict", on_mismatch=on_mismatch)
    return tune_study(StudyInputs.read(**files), spec=spec, bo=BOSettings.from_config(BO),
                      context=context, mode="penalty", seed=0)


def copy_inputs(files: dict[str, Path], folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True)
    out = {}
    for key, path in files.items():
        out[key] = folder / path.name
        out[key].write_bytes(path.read_bytes())
    return out


def test_file_digest_is_the_sha256_of_the_bytes(tmp_path):
    path = tmp_path / "blob"
    data = bytes(range(256)) * 10_000  # 2.5 MB: several blocks
    path.write_bytes(data)
    assert io.file_digest(path) == hashlib.sha256(data).hexdigest()
    path.write_bytes(data[:-1] + b"\x00")
    assert io.file_digest(path) != hashlib.sha256(data).hexdigest()
    with pytest.raises(FileNotFoundError, match="nope"):
        io.file_digest(tmp_path / "nope")


def test_inputs_digest_records_each_fact(tiny):
    digests = file_digests(tiny)
    assert sorted(digests) == ["design", "svm_model", "trainset", "unit"]
    record = inputs_digest(digests, hubbard=HUBBARD, material=Material())
    assert record["files"] == digests and record["hubbard"]["coulomb"] == "fourier"
    assert record["material"] == {"effective_mass": 0.06, "eps_r": 16.0, "carrier": "electron"}
    assert record == inputs_digest(dict(reversed(digests.items())), hubbard=HUBBARD,
                                   material=Material())  # order-free
    other = inputs_digest(digests, hubbard=HubbardSettings(coulomb="fourier", n_shell=3),
                          material=Material())
    assert other["digest"] != record["digest"]
    assert StudyInputs.read(**tiny).file_digests == digests


def test_changed_unit_file_sets_aside_in_the_workflow_and_raises_in_the_library(
    tiny, tmp_path, caplog
):
    db = tmp_path / "tiny-penalty-s0.db"
    first, _, _ = tune(tiny, db)
    assert len(first.trials) == 2
    assert engine.stored_settings(first)["inputs"]["files"] == file_digests(tiny)
    # unchanged inputs resume: the trial count continues
    assert len(tune(tiny, db, n_trials=3)[0].trials) == 3
    changed = copy_inputs(tiny, tmp_path / "changed")
    touch_data(changed["unit"])
    before = db.stat().st_mtime_ns
    with pytest.raises(ValueError, match=r"other settings or inputs \(inputs\.files\.unit: "
                                         r"[^,]*\); to start afresh delete .*-s0\.db"):
        tune(changed, db, n_trials=3)
    assert db.stat().st_mtime_ns == before
    with caplog.at_level(logging.WARNING, logger="qdlib.tuning.engine"):
        fresh, _, _ = tune(changed, db, n_trials=3, on_mismatch="set_aside")
    assert len(fresh.trials) == 3
    assert fresh.trials[0].datetime_start > first.trials[-1].datetime_complete
    (stale,) = tmp_path.glob("tiny-penalty-s0.db.stale-*")
    assert "inputs.files.unit" in caplog.text and stale.name in caplog.text
    old = optuna.load_study(study_name="tiny-penalty-s0", storage=f"sqlite:///{stale}")
    assert len(old.trials) == 3
    assert engine.stored_settings(old)["inputs"]["files"]["unit"] == io.file_digest(tiny["unit"])


def test_other_hubbard_settings_set_aside_too(tiny, tmp_path):
    db = tmp_path / "s.db"
    tune(tiny, db)
    other = HubbardSettings(coulomb="fourier", margin_nm=80.0, n_shell=3)
    with pytest.raises(ValueError, match=r"inputs\.hubbard\.n_shell: 6 -> 3"):
        tune(tiny, db, hubbard=other)
    study, _, _ = tune(tiny, db, hubbard=other, on_mismatch="set_aside")
    assert engine.stored_settings(study)["inputs"]["hubbard"]["n_shell"] == 3
    assert len(list(tmp_path.glob("s.db.stale-*"))) == 1


def test_dataset_provenance_is_what_the_cli_compares(tiny, tmp_path):
    _, dataset, _ = tune(tiny, tmp_path / "s.db")
    record = inputs_digest(file_digests(tiny), hubbard=HUBBARD, material=Material())
    current = study_provenance(record, study=STUDY, bo=BO | {"studies": {}},
                               bounds_V=[-1.0, 2.0], label="strict", mode="penalty", seed=0)
    assert provenance_differences(dataset.attrs["provenance"], current) == {}
    longer = study_provenance(record, study=STUDY | {"n_trials": 9}, bo=BO | {"tolerance": 0.1},
                              bounds_V=[-1.0, 2.0], label="strict", mode="penalty", seed=0)
    assert provenance_differences(dataset.attrs["provenance"], longer) == {}  # may change
    looser = study_provenance(record, study=STUDY | {"tolerance": 0.2}, bo=BO,
                              bounds_V=[-1.0, 2.0], label="strict", mode="penalty", seed=0)
    assert provenance_differences(dataset.attrs["provenance"], looser) == {}  # judges only
    # A U target enters the loss, so the engine would refuse (or set aside) the study: so does
    # the comparison of the dataset.
    with_U = study_provenance(record, study=STUDY | {"U_target_meV": 9.0}, bo=BO,
                              bounds_V=[-1.0, 2.0], label="strict", mode="penalty", seed=0)
    assert sorted(provenance_differences(dataset.attrs["provenance"], with_U)) == [
        "study.U_target_meV"]
    moved = study_provenance(record, study=STUDY | {"t_target_meV": 0.4}, bo=BO,
                             bounds_V=[-1.0, 2.0], label="paper", mode="penalty", seed=0)
    assert sorted(provenance_differences(dataset.attrs["provenance"], moved)) == [
        "label", "study.t_target_meV"]
    assert provenance_differences(None, current) == {"provenance": ("missing", "recorded")}


# --- chains: the whole file goes aside, the steps checked before are kept ----------------


def chain_run(storage, inputs, **kwargs):
    from test_tuning_chain import run

    return run(3, n_trials=6, sampler="random", storage=storage, inputs=inputs, **kwargs)


def test_chain_set_aside_keeps_the_steps_checked_before(tmp_path):
    path = tmp_path / "chain.db"
    first = chain_run(path, {"digest": "a"})
    assert [s.study.study_name for s in first.steps] == ["chain.step0", "chain.step1"]
    n1 = len(first.steps[1].study.trials)
    # other inputs: every step is set aside, the chain starts afresh in a new file
    with pytest.raises(ValueError, match=r"inputs\.digest: \"a\" -> \"b\""):
        chain_run(path, {"digest": "b"})
    chain_run(path, {"digest": "b"}, on_mismatch="set_aside")
    (stale,) = tmp_path.glob("chain.db.stale-*")
    names = {s.study_name for s in optuna.get_all_study_summaries(f"sqlite:///{stale}")}
    assert names == {"chain.step0", "chain.step1"}
    stale.unlink()
    # only step 1 differs (its stored settings edited): step 0 is copied back, step 1 redone
    step1 = optuna.load_study(study_name="chain.step1", storage=f"sqlite:///{path}")
    settings = engine.stored_settings(step1)
    settings["metadata"]["chain"]["mirror_start"] = True
    step1.set_user_attr(engine._SETTINGS_ATTR, settings)
    step0_trials = len(optuna.load_study(study_name="chain.step0",
                                         storage=f"sqlite:///{path}").trials)
    again = chain_run(path, {"digest": "b"}, on_mismatch="set_aside")
    (stale,) = tmp_path.glob("chain.db.stale-*")
    assert len(again.steps[0].study.trials) == step0_trials
    redone = engine.stored_settings(again.steps[1].study)
    assert redone["metadata"]["chain"]["mirror_start"] is False
    fresh = {s.study_name: s.n_trials for s in optuna.get_all_study_summaries(f"sqlite:///{path}")}
    assert fresh["chain.step0"] == step0_trials
    old = optuna.load_study(study_name="chain.step1", storage=f"sqlite:///{stale}")
    assert engine.stored_settings(old)["metadata"]["chain"]["mirror_start"] is True
    assert len(old.trials) == n1


def test_chain_metadata_records_what_changes_the_physics(tmp_path):
    path = tmp_path / "chain.db"
    chain_run(path, None)
    with pytest.raises(ValueError, match=r"metadata\.chain\.mirror_start: false -> true"):
        chain_run(path, None, mirror_start=True)
