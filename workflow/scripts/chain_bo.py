"""Rule `chain`: iterative BO of an N-dot chain -> chain_bo.nc and chain_bo.json.

A database made with other settings or inputs is set aside (as in bo_study.py).
"""

from qdlib import io, runlog
from qdlib.hubbard.certificate import ManyBodySettings
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tuning.settings import BOSettings
from qdlib.tuning.studies import StudyContext, StudyInputs, tune_chain

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
cfg = sm.params.chain
log.info("chain %s: %s", sm.wildcards.chain, cfg)
_, dataset, summary = tune_chain(
    StudyInputs.read(**sm.input),
    name=sm.wildcards.chain,
    chain=cfg,
    bo=BOSettings.located(sm.params.bo, sm.config["bo"]),
    context=StudyContext(
        bounds_V=sm.params.bounds,
        hubbard=HubbardSettings.from_config(sm.params.hubbard),
        material=Material.from_config(sm.params.material),
        storage=sm.params.database,
        label=sm.params.label,
        progress=True,
        on_mismatch="set_aside",
        manybody=ManyBodySettings.from_config(sm.params.manybody),
    ),
)
log.info("summary: %s", summary)
io.save(dataset, sm.output.dataset)  # its provenance: chain config, bo and inputs digest
io.save_json(summary, sm.output.summary)
