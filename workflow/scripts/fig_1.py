"""Rule `fig1`: designs, unit potentials, training sets -> results/figures/fig1.png."""

from qdlib import io, runlog
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.plots.data import reference_potential
from qdlib.plots.figures import plot_fig1
from qdlib.plots.style import save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
material = Material.from_config(sm.params.material)
designs, potentials, voltages = {}, {}, {}
for k, (name, table_V) in enumerate(zip(sm.params.names, sm.params.table_V, strict=True)):
    designs[name] = io.load(sm.input.design[k])
    record = design_record(designs[name])
    ref = reference_potential(
        io.load(sm.input.unit[k]), io.load(sm.input.trainset[k]), window=list(record.window_gates),
        fixed_V=record.fixed_voltages_V, table_V=table_V, material=material,
        label=sm.params.label,
    )
    log.info("%s: potential at %s (%s)", name, ref.voltages_V, ref.origin)
    voltages[name], potentials[name] = ref.voltages_V, ref.potential
fig = plot_fig1(designs, potentials, voltages, radius_nm=float(sm.params.radius_nm))
save_png(fig, sm.output[0])
