"""Rule `manybody_convergence`: unit potentials -> manybody_convergence.nc (M, h)."""

from qdlib import io, runlog
from qdlib.hubbard.certificate import ManyBodySettings
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch
from qdlib.tables.many_body import certificate_convergence

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
tables, material = sm.params.tables, Material.from_config(sm.params.material)
settings, cfg = HubbardSettings.from_config(sm.params.hubbard), sm.params.manybody
unit, design = io.load(sm.input.unit), io.load(sm.input.design)
window = potential_at_pitch(unit, design_record(design).voltages(tables["voltages_V"]),
                            centres_nm=design["dot_centre_nm"].values, material=material,
                            margin_nm=settings.margin_nm)
ds = certificate_convergence(window.potential, window.centres_nm, material=material,
                             settings=settings, manybody=ManyBodySettings.from_config(cfg),
                             n_orbitals=cfg["convergence_orbitals"],
                             refinements=cfg["convergence_refinements"])
log.info("charge gap (refinement, M):\n%s", ds["charge_gap_device"].round(4).to_series())
io.save(ds, sm.output[0], provenance_json=io.provenance(
    tables=tables, hubbard=sm.params.hubbard, manybody=cfg))
