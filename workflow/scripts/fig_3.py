"""Rule `fig3`: hubbard_vs_pitch.nc and hubbard_vs_barrier.nc -> results/figures/fig3.png."""

from qdlib import io, runlog
from qdlib.plots.figures import plot_fig3
from qdlib.plots.style import save_png

sm = snakemake  # noqa: F821 -- injected by Snakemake
runlog.setup(sm.log[0])
pitch = {d: io.load(p) for d, p in zip(sm.params.pitch_designs, sm.input.pitch, strict=True)}
barrier = {d: io.load(p) for d, p in zip(sm.params.barrier_designs, sm.input.barrier,
                                         strict=True)}
save_png(plot_fig3(pitch, barrier), sm.output[0])
