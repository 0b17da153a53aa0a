"""Rule `fig1`: designs, unit potentials, training sets -> results/figures/fig1.png."""

from qdlib import io, runlog
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.plots.data import reference_potential
from qdlib.plots.figures import plot_fig1, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
material = Material.from_config(sm.params.material)
designs, potentials, voltages = {}, {}, {}
for k, (name, spec) in enumerate(zip(sm.params.names, sm.params.specs, strict=True)):
    designs[name] = io.load(sm.input.design[k])
    unit = io.load(sm.input.unit[k])
    window, fixed = window_spec(spec, [str(g) for g in unit["gate"].values])
    ref = reference_potential(
        unit, io.load(sm.input.trainset[k]), window=window, fixed_V=fixed,
        table_V=(spec.get("tables") or {}).get("voltages_V"), material=material,
        label=sm.params.label,
    )
    log.info("%s: potential at %s (%s)", name, ref.voltages_V, ref.origin)
    voltages[name], potentials[name] = ref.voltages_V, ref.potential
fig = plot_fig1(designs, potentials, voltages, radius_nm=float(sm.params.radius_nm))
save_png(fig, sm.output[0])
