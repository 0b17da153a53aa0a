"""Rule `bo_study`: one (resumable) Optuna study -> {study}-{mode}-s{seed}.nc and .json."""

from threadpoolctl import threadpool_limits

from qdlib import bo, io, runlog, svm
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.objective import DotArray, HubbardSettings, TwoDotObjective

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
study_cfg, cfg = sm.params.study, sm.params.bo
unit = io.load(sm.input.unit)
window, fixed = window_spec(sm.params.spec, [str(g) for g in unit["gate"].values])
seed = int(sm.wildcards.seed)
dots = DotArray(
    unit=unit,
    tuned=tuple(window),
    fixed_V=fixed,
    centres_nm=io.load(sm.input.design)["dot_centre_nm"].values,
    bounds_V=tuple(sm.params.bounds),
    material=Material.from_config(sm.params.material),
    hubbard=HubbardSettings.from_config(sm.params.hubbard),
    seed=seed,
)
objective = TwoDotObjective(dots=dots, svm=svm.load_model(sm.input.svm))
low, high = sm.params.bounds
space = bo.SearchSpace(
    gates=tuple(window),
    low_V=(low,) * len(window),
    high_V=(high,) * len(window),
    pitch_nm=tuple(cfg["pitch_bounds_nm"]),
)
storage = cfg["storage"] or sm.params.database
name = f"{sm.wildcards.study}-{sm.wildcards.mode}-s{seed}"
log.info(
    "study %s: t~ = %g meV, mode %s, up to %d trials, storage %s",
    name,
    study_cfg["t_target_meV"],
    sm.wildcards.mode,
    cfg["n_trials"],
    storage,
)
with threadpool_limits(limits=1):  # fixed thread count: reproducible GP trajectories
    study = bo.run_study(
        objective,
        space=space,
        n_trials=int(cfg["n_trials"]),
        t_target_meV=float(study_cfg["t_target_meV"]),
        seed=seed,
        storage=storage,
        study_name=name,
        mode=sm.wildcards.mode,
        tolerance=float(cfg["tolerance"]),
        U_target_meV=study_cfg["U_target_meV"],
        sampler=study_cfg["sampler"],
        n_startup_trials=int(cfg["n_startup_trials"]),
        stop_on_target=study_cfg["U_target_meV"] is None,
        progress=True,
    )
summary = bo.study_summary(
    study, tolerance=float(cfg["tolerance"]), U_target_meV=study_cfg["U_target_meV"]
)
log.info("summary: %s", summary)
io.save(
    bo.study_dataset(
        study, tolerance=float(cfg["tolerance"]), U_target_meV=study_cfg["U_target_meV"]
    ),
    sm.output.dataset,
    provenance_json=io.provenance(study=study_cfg, bo=cfg, seed=seed),
)
io.save_json(summary, sm.output.summary)
