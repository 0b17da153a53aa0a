"""Rule `svm_vs_pitch`: the SVM's verdict against labels at each solved pitch -> svm_vs_pitch.nc."""

from qdlib import io, runlog
from qdlib.electrostatics.pitch import PitchStack
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states import svm
from qdlib.states.sites import HubbardSettings
from qdlib.states.trainset import label_settings
from qdlib.tables.svm_pitch import balanced_samples, svm_vs_pitch

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
labels = sm.params.labels
record = design_record(io.load(sm.input.design))
voltages = balanced_samples(io.load(sm.input.trainset), label=sm.params.label,
                            n=int(sm.params.n), seed=int(sm.params.seed))
ds = svm_vs_pitch(
    PitchStack.read(sm.input.stack),
    svm.load_model(sm.input.svm_model),
    voltages,
    label=sm.params.label,
    window_gates=list(record.window_gates),
    fixed_voltages=dict(record.fixed_voltages_V),
    material=Material.from_config(sm.params.material),
    window_margin_nm=float(sm.params.trainset["window_margin_nm"]),
    **label_settings(labels),
    hubbard=HubbardSettings.from_config(sm.params.hubbard),
)
for a in ds["pitch"].values:
    row = ds.sel(pitch=a)
    log.info("pitch %g nm: accuracy %.3f, recall %.3f, rejection success %.3f, precision %.3f",
             a, row["accuracy"], row["recall"], row["rejection_success"], row["precision"])
io.save(ds, sm.output[0], provenance_json=io.provenance(n=sm.params.n, labels=labels,
                                                        label=sm.params.label))
