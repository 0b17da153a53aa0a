# Shared helpers: validated config, design list, wildcard constraints.
import qdlib
from qdlib.config import ConfigError, resolve_path
from qdlib.config import validate as validate_config
from qdlib.design import all_designs, validation_designs, variant_designs
from qdlib.tuning.studies import study_stem
from snakemake.exceptions import WorkflowError

try:
    validate_config(config)
except ConfigError as err:
    raise WorkflowError(f"invalid configuration:\n{err}") from None

DESIGNS = list(config["designs"])
# Every design with a Poisson solve: the configured ones plus the geometry variants,
# re-spaced copies and chains that the tables and chain studies need.
try:
    DESIGN_SPECS = all_designs(config)
except ValueError as err:
    raise WorkflowError(f"invalid configuration: {err}") from None
for _name, _study in config["bo"]["studies"].items():
    if _study["design"] not in config["designs"]:
        raise WorkflowError(
            f"invalid configuration at 'bo.studies.{_name}.design': no design named "
            f"{_study['design']!r}; designs are {DESIGNS}"
        )
QDLIB_VERSION = qdlib.__version__
# What every study and chain reads of the bo block: all but the studies themselves, so that
# changing one study does not rerun the others.
BO_SETTINGS = {k: v for k, v in config["bo"].items() if k != "studies"}
SVM_LABEL = "strict" if config["labels"]["strict"] else "paper"


wildcard_constraints:
    design="|".join(DESIGN_SPECS) if DESIGN_SPECS else "(?!)",
    study="[A-Za-z][A-Za-z0-9]*",
    mode="penalty|constraint",
    seed="[0-9]+",
    shard="[0-9]+",


def design_files(wildcards):
    """The image and legend of an image design, so that editing them reruns the design."""
    spec = DESIGN_SPECS[wildcards.design]
    if spec["kind"] != "image":
        return {}
    return {
        "image": str(resolve_path(spec["image"])),
        "legend": str(resolve_path(spec["legend"])),
    }


def tables(design):
    return config["designs"][design].get("tables") or {}


def validation_units(wildcards):
    """Unit potentials of a model design re-solved at each validation pitch, in order."""
    pitches = validation_designs(wildcards.design, config["designs"][wildcards.design])
    return [f"results/{name}/unit_potentials.nc" for name in pitches.values()]


def variant_units(wildcards):
    """Unit potentials of the geometry variants of a model design, in order."""
    variants = variant_designs(wildcards.design, config["designs"][wildcards.design])
    return [f"results/{name}/unit_potentials.nc" for name in variants]


def hubbard_targets():
    """Table files of every design that configures them."""
    out = []
    for name in DESIGNS:
        spec = tables(name)
        if not spec:
            continue
        out.append(f"results/{name}/hubbard_vs_pitch.nc")
        if spec.get("barrier_V"):
            out.append(f"results/{name}/hubbard_vs_barrier.nc")
        if spec.get("validation_pitches_nm"):
            out.append(f"results/{name}/hubbard_validation.nc")
    return out


def study_targets():
    """Dataset and summary of every configured study, per mode and seed."""
    out = []
    for name, study in config["bo"]["studies"].items():
        for mode in study["modes"]:
            for seed in study["seeds"]:
                stem = study_stem("results", study["design"], name, mode, seed)
                out += [f"{stem}.nc", f"{stem}.json"]
    return out


def study_config(wildcards):
    study = config["bo"]["studies"][wildcards.study]
    if study["design"] != wildcards.design:
        raise WorkflowError(f"study {wildcards.study!r} belongs to design {study['design']!r}")
    return study


def chain_svm_design(wildcards):
    """The two-dot design whose SVM and training set gate a chain."""
    return config["chains"][wildcards.chain]["svm_design"]
