"""Rule `hubbard_vs_pitch`: unit potentials (nominal + variants) -> hubbard_vs_pitch.nc."""

import re

import xarray as xr

from qdlib import io, runlog
from qdlib.electrostatics.pitch import read_units, realisation
from qdlib.hubbard.screening import device_electrostatics
from qdlib.layouts.design import design_record
from qdlib.material import Material
from qdlib.states.sites import HubbardSettings
from qdlib.tables.sweeps import table_vs_pitch

sm = snakemake  # noqa: F821 -- injected by Snakemake
log = runlog.setup(sm.log[0])
tables, cfg = sm.params.tables, sm.params.hubbard
material = Material.from_config(sm.params.material)
design = io.load(sm.input.design)
centres = design["dot_centre_nm"].values
# The variants re-place the same gates, so they share the nominal design's record.
voltages = design_record(design).voltages(tables["voltages_V"])
labels = ["nominal"] + [
    ", ".join(f"{k}={v:g}" for k, v in variant.items()) for variant in tables["variants"]
]
settings = HubbardSettings.from_config(cfg)
records = [sm.input.design, *sm.input.variant_designs]
# The nominal geometry at its stack's re-placed gates where it has one; each variant is one
# solve, so its pitch is by translation.
units = [
    read_units(sm.input.nominal, getattr(sm.input, "stack", None)),
    *(io.load(path) for path in sm.input.variants),
]
parts = []
for label, unit, record in zip(labels, units, records, strict=True):
    log.info("%s: t, U vs pitch at %s (%s)", label, voltages, realisation(unit))
    parts.append(
        table_vs_pitch(
            unit,
            voltages,
            tables["pitches_nm"],
            centres_nm=centres,
            material=material,
            settings=settings,
            seed=sm.params.seed,
            electrostatics=device_electrostatics(io.load(record), settings.well_width_nm),
        )
    )
ds = xr.concat(parts, dim="variant", combine_attrs="override")
# Each variant's invalid points, with their reasons (override keeps only the first's); each
# entry of a table's "failures" starts with its "pitch ... nm".
failures = [
    f"{label}: {entry}"
    for label, part in zip(labels, parts, strict=True)
    for entry in re.split(r"; (?=pitch )", part.attrs["failures"])
    if entry
]
for failure in failures:
    log.warning("no valid model at %s", failure)
ds.attrs["failures"] = "; ".join(failures)
# The geometries differ in how their pitch is realised: each says so in variant_pitch_method.
for key in ("pitch_method", "pitch_realisation"):
    ds.attrs.pop(key, None)
ds = ds.assign_coords(
    variant=(
        "variant",
        labels,
        {"units": "1", "long_name": "gate geometry (nominal or the changed parameter)"},
    ),
    variant_pitch_method=(
        "variant",
        [part.attrs["pitch_method"] for part in parts],
        {"units": "1", "long_name": "how the pitch is realised: replaced gates or translation"},
    ),
)
io.save(ds, sm.output[0], provenance_json=io.provenance(tables=tables, hubbard=cfg))
