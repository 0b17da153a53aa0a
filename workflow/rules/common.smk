# Shared helpers: validated config, design list, wildcard constraints.
import qdlib
from qdlib.config import ConfigError, resolve_path
from qdlib.config import validate as validate_config
from qdlib.design import derived_designs
from snakemake.exceptions import WorkflowError

try:
    validate_config(config)
except ConfigError as err:
    raise WorkflowError(f"invalid configuration:\n{err}") from None

DESIGNS = list(config["designs"])
# Every design with a Poisson solve: the configured ones plus the geometry variants and
# re-spaced copies that the Hubbard tables of model designs need.
DESIGN_SPECS = dict(config["designs"])
for _name, _spec in config["designs"].items():
    try:
        DESIGN_SPECS.update(derived_designs(_name, _spec))
    except ValueError as err:
        raise WorkflowError(f"invalid configuration: {err}") from None
for _name, _chain in config["chains"].items():
    if _name in DESIGN_SPECS:
        raise WorkflowError(f"invalid configuration: chain {_name!r} has the name of a design")
    _base = config["designs"].get(_chain["svm_design"])
    if _base is None or _base["kind"] != "model":
        raise WorkflowError(
            f"invalid configuration at 'chains.{_name}.svm_design': "
            f"{_chain['svm_design']!r} is not a model design of 'designs'"
        )
    # The N-dot chain: the SVM design's geometry with N dots.
    DESIGN_SPECS[_name] = {
        k: v for k, v in _base.items() if k not in ("tables", "window_gates", "fixed_voltages_V")
    } | {"n_dots": _chain["n_dots"]}
for _name, _study in config["bo"]["studies"].items():
    if _study["design"] not in config["designs"]:
        raise WorkflowError(
            f"invalid configuration at 'bo.studies.{_name}.design': no design named "
            f"{_study['design']!r}; designs are {DESIGNS}"
        )
QDLIB_VERSION = qdlib.__version__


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
    """Unit potentials of a model design re-solved at each validation pitch, by pitch."""
    spec = config["designs"][wildcards.design]
    return {
        f"a{k}": f"results/{wildcards.design}-a{k}/unit_potentials.nc"
        if float(a) != float(spec["pitch_nm"])
        else f"results/{wildcards.design}/unit_potentials.nc"
        for k, a in enumerate(tables(wildcards.design).get("validation_pitches_nm", []))
    }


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
                stem = f"results/{study['design']}/bo/{name}-{mode}-s{seed}"
                out += [f"{stem}.nc", f"{stem}.json"]
    return out


def study_config(wildcards):
    study = config["bo"]["studies"][wildcards.study]
    if study["design"] != wildcards.design:
        raise WorkflowError(f"study {wildcards.study!r} belongs to design {study['design']!r}")
    return study
