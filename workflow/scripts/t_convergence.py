"""Rule `t_convergence`: unit potentials -> t_convergence.nc (grid spacing, n_shell)."""

from qdlib import io, runlog
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch
from qdlib.tables.convergence import t_convergence

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
tables, material = sm.params.tables, Material.from_config(sm.params.material)
settings = HubbardSettings.from_config(sm.params.hubbard)
unit, design = io.load(sm.input.unit), io.load(sm.input.design)
record, centres = design_record(design), design["dot_centre_nm"].values
gate, values = tables["barrier_gate"], tables["convergence_barrier_V"]
windows = []
for v in values:
    voltages = record.voltages({**tables["voltages_V"], gate: v})
    windows.append(potential_at_pitch(unit, voltages, centres_nm=centres, material=material,
                                      margin_nm=settings.margin_nm))
log.info("t convergence at %s = %s V", gate, values)
ds = t_convergence([w.potential for w in windows], [w.centres_nm for w in windows],
                   material=material, settings=settings)
ds["barrier_voltage"] = ("case", list(values), {"units": "V", "long_name": f"voltage on {gate}"})
log.info("t_rel_error (case, basis, spacing):\n%s", ds["t_rel_error"].round(4).to_series())
io.save(ds, sm.output[0], provenance_json=io.provenance(tables=tables, hubbard=sm.params.hubbard))
