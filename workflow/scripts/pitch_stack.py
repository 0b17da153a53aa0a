"""Rule `pitch_stack`: the re-placed solves of a design -> unit_potentials_vs_pitch.nc."""

from qdlib import io, runlog
from qdlib.electrostatics.pitch import PitchStack

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
stack = PitchStack.from_solves(
    sm.params.pitches,
    [io.load(path) for path in sm.input.units],
    [io.load(path)["dot_centre_nm"].values for path in sm.input.designs],
    nominal_pitch_nm=float(sm.params.nominal),
)
log.info("stacked %d solves at %s nm", len(sm.params.pitches), sm.params.pitches)
io.save(stack.units, sm.output[0], provenance_json=io.provenance(pitches=sm.params.pitches))
