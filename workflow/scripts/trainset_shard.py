"""Rule `trainset_shard`: label samples [k n / K, (k + 1) n / K) of the seeded stream."""

from qdlib import io, runlog
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.states.trainset import compute_shard, label_settings

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg, labels = sm.params.trainset, sm.params.labels
unit = io.load(sm.input.unit)
design = io.load(sm.input.design)
record = design_record(design)
window, fixed = list(record.window_gates), dict(record.fixed_voltages_V)
shard, n_shards = int(sm.wildcards.shard), int(cfg["n_shards"])
log.info(
    "shard %d of %d: %d samples of %s in %s V, fixed %s",
    shard,
    n_shards,
    cfg["n_samples"],
    window,
    cfg["bounds_V"],
    fixed,
)
ds = compute_shard(
    unit,
    n_total=int(cfg["n_samples"]),
    bounds_V=[cfg["bounds_V"]] * len(window),
    seed=int(sm.params.seed),
    shard=shard,
    n_shards=n_shards,
    window_gates=window,
    centres_nm=design["dot_centre_nm"].values,
    window_margin_nm=float(cfg["window_margin_nm"]),
    fixed_voltages=fixed,
    material=Material.from_config(sm.params.material),
    **label_settings(labels),
    hubbard=HubbardSettings.from_config(sm.params.hubbard),
    progress=True,
)
log.info(
    "shortcut %.1f %%, accepted strict %.2f %%, paper %.2f %%, model %.2f %% "
    "(%d of %d strict-accepted samples hold no N-site model)",
    100 * float(ds["shortcut"].mean()),
    100 * float(ds["label_strict"].mean()),
    100 * float(ds["label_paper"].mean()),
    100 * float(ds["label_model"].mean()),
    int((ds["model_checked"] - ds["model_valid"]).sum()),
    int(ds["model_checked"].sum()),
)
io.save(
    ds,
    sm.output[0],
    provenance_json=io.provenance(
        trainset=cfg, labels=labels, hubbard=sm.params.hubbard, seed=sm.params.seed
    ),
)
