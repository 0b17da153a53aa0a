"""Rule `trainset`: gather the shards into results/{design}/trainset.nc."""

from qdlib import io, runlog
from qdlib.states.trainset import gather

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
shards = [io.load(path) for path in sm.input]
ds = gather(shards)
log.info(
    "%d samples; shortcut %.1f %%, accepted strict %.2f %%, paper %.2f %%, model %.2f %% "
    "(%d of %d strict-accepted samples hold no N-site model)",
    ds.sizes["sample"],
    100 * float(ds["shortcut"].mean()),
    100 * float(ds["label_strict"].mean()),
    100 * float(ds["label_paper"].mean()),
    100 * float(ds["label_model"].mean()),
    int((ds["model_checked"] - ds["model_valid"]).sum()),
    int(ds["model_checked"].sum()),
)
io.save(ds, sm.output[0], provenance_json=shards[0].attrs.get("provenance"))
