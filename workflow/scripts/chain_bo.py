"""Rule `chain`: iterative BO of an N-dot chain -> chain_bo.nc and chain_bo.json."""

from threadpoolctl import threadpool_limits

from qdlib import chain, io, runlog, svm
from qdlib.material import Material
from qdlib.objective import ChainPhysics, DotArray, HubbardSettings
from qdlib.design import design_record
from qdlib.tune import chain_warm_start, start_pitch_nm

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg, bo_cfg = sm.params.chain, sm.params.bo
unit = io.load(sm.input.unit)
dots = DotArray(
    unit=unit,
    tuned=tuple(str(g) for g in unit["gate"].values),
    fixed_V={},
    centres_nm=io.load(sm.input.design)["dot_centre_nm"].values,
    bounds_V=tuple(sm.params.bounds),
    material=Material.from_config(sm.params.material),
    hubbard=HubbardSettings.from_config(sm.params.hubbard),
    seed=int(cfg["seed"]),
)
physics = ChainPhysics(dots=dots, svm=svm.load_model(sm.input.svm))
start = chain_warm_start(
    io.load(sm.input.trainset),
    physics.svm,
    n=int(bo_cfg["warm_start_trials"]),
    label=sm.params.label,
    pitch_nm=start_pitch_nm(design_record(io.load(sm.input.design)), bo_cfg["pitch_bounds_nm"]),
    seed=int(cfg["seed"]),
    lowest_barrier_fraction=float(bo_cfg["warm_start_fraction"]),
)
log.info(
    "chain %s: %d dots, t~ = %g meV within %g, up to %d trials a step",
    sm.wildcards.chain,
    cfg["n_dots"],
    cfg["t_target_meV"],
    cfg["tolerance"],
    cfg["n_trials"],
)
with threadpool_limits(limits=1):
    result = chain.run_chain(
        physics.classify,
        physics.evaluate,
        n_dots=int(cfg["n_dots"]),
        n_trials=int(cfg["n_trials"]),
        t_target_meV=float(cfg["t_target_meV"]),
        pitch_bounds_nm=bo_cfg["pitch_bounds_nm"],
        voltage_bounds_V=sm.params.bounds,
        seed=int(cfg["seed"]),
        storage=bo_cfg["storage"] or sm.params.database,
        study_name=sm.wildcards.chain,
        mode=cfg["mode"],
        tolerance=float(cfg["tolerance"]),
        n_startup_trials=int(bo_cfg["n_startup_trials"]),
        penalty_slope=float(bo_cfg["penalty_slope"]),
        initial_points=start,
        uniform_barriers=bool(cfg["uniform_barriers"]),
        mirror_start=bool(cfg["mirror_start"]),
        progress=True,
    )
summary = chain.chain_summary(result)
log.info("summary: %s", summary)
io.save(
    chain.chain_dataset(result),
    sm.output.dataset,
    provenance_json=io.provenance(chain=cfg, bo=bo_cfg),
)
io.save_json(summary, sm.output.summary)
