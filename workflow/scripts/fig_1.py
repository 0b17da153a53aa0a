"""Rule `fig1`: designs, unit potentials, training sets -> results/figures/fig1.png."""

from qdlib import io, runlog
from qdlib.design import window_spec
from qdlib.material import Material
from qdlib.plots.data import reference_voltages
from qdlib.plots.figures import plot_fig1, save_png
from qdlib.potential import potential_energy_meV

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
material = Material.from_config(sm.params.material)
designs, potentials, voltages = {}, {}, {}
for k, (name, spec) in enumerate(zip(sm.params.names, sm.params.specs, strict=True)):
    designs[name] = io.load(sm.input.design[k])
    unit = io.load(sm.input.unit[k])
    window, fixed = window_spec(spec, [str(g) for g in unit["gate"].values])
    window_V, origin = reference_voltages(
        window, (spec.get("tables") or {}).get("voltages_V"), io.load(sm.input.trainset[k]),
        label=sm.params.label,
    )
    voltages[name] = {**window_V, **fixed}
    log.info("%s: potential at %s (%s)", name, voltages[name], origin)
    potentials[name] = potential_energy_meV(unit, voltages[name], material=material)
fig = plot_fig1(designs, potentials, voltages, radius_nm=float(sm.params.radius_nm))
save_png(fig, sm.output[0])
