"""Rule `fig_lattice`: an array's design, unit potentials and lattice table -> lattice PNG."""

from qdlib import io, runlog
from qdlib.material import Material
from qdlib.plots.data import lattice_point, lattice_potential
from qdlib.plots.figures import plot_lattice, save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
design, table = io.load(sm.input.design), io.load(sm.input.table)
point = lattice_point(table)
potential = None
if point is not None:
    material = Material.from_config(sm.params.material)
    potential = lattice_potential(io.load(sm.input.unit), table, point, material=material)
log.info("showing row %s of the table", point)
save_png(plot_lattice(design, potential, table, point, name=sm.wildcards.design), sm.output[0])
