"""Rule `fig_lattice`: an array's design, unit potentials, lattice table (and its study's
simulator card) -> lattice PNG."""

import json
from pathlib import Path

from qdlib import io, runlog
from qdlib.electrostatics.potential import potential_energy_meV
from qdlib.material import Material
from qdlib.plots.style import save_png
from qdlib.plots.tuning_data import card_lattice, lattice_point, lattice_potential
from qdlib.plots.tuning_figures import plot_lattice

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
design, table, unit = io.load(sm.input.design), io.load(sm.input.table), io.load(sm.input.unit)
material = Material.from_config(sm.params.material)
point = lattice_point(table)
potential, pick, label = None, None, ""
summary = json.loads(Path(sm.input.summary).read_text()) if "summary" in sm.input.keys() else {}
card = summary.get("card")
if card is not None:
    pick = card_lattice(card, table["bond_barrier"].values)
    potential = potential_energy_meV(unit, card["voltages_V"], material=material)
    label = f"tuned ({Path(sm.input.summary).stem})"
    log.info("showing the study's pick, %s", label)
elif point is not None:
    potential = lattice_potential(unit, table, point, material=material)
    log.info("showing row %s of the table", point)
save_png(plot_lattice(design, potential, table, point, name=sm.wildcards.design, pick=pick,
                      pick_label=label), sm.output[0])
