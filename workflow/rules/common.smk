# Shared helpers: validated config, design list, wildcard constraints.
import qdlib
from qdlib.config import ConfigError, design_hubbard, resolve_path, run_dir, run_studies
from qdlib.config import effective as effective_config
from qdlib.config import naming_source
from qdlib.config import overlay as overlay_config
from qdlib.config import read as read_config
from qdlib.electrostatics.memory import design_job_mb
from qdlib.layouts.design import (
    all_designs,
    geometry_spec,
    on_lattice,
    pitch_designs,
    runs_window,
    validation_designs,
    variant_designs,
)
from qdlib.run_checks import check_claim, claim_folder
from qdlib.states.svm import svm_slices
from qdlib.states.trainset import trainset_slices
from qdlib.tuning.settings import what_a_study_computes
from qdlib.tuning.storage import connect_storage
from qdlib.tuning.studies import study_stem
from snakemake.exceptions import WorkflowError

try:
    # Each --configfile read again by qdlib's reader, as `qdlib validate` reads it: Snakemake's
    # YAML 1.1 loader takes 1e-6 for a string and lets repeated keys pass. Later files and
    # --config values lay over earlier ones; the whole is "the default run, changed here"
    # (qdlib.config.overlay), named after its first file unless it is the default run.
    _user = {}
    for _path in workflow.overwrite_configfiles:
        _user = overlay_config(_user, read_config(_path))
    _user = overlay_config(_user, dict(workflow.config_settings.config))
    _effective = effective_config(_user, sources=workflow.overwrite_configfiles)
except ConfigError as err:
    raise WorkflowError(f"invalid configuration:\n{err}") from None
config.clear()
config.update(_effective)
# From here on the config holds the studies this run makes: the baselines only when
# run.baselines is on (`make baselines`), so that every rule, figure and the report agree.
config["bo"]["studies"] = run_studies(config)
# Where this run writes: results/, logs/, benchmarks/out/ (in {run.name}/ for a named run).
RESULTS = run_dir(config, "results")
# A run named after its config file: that file's folder, not another file's of that name.
NAMED_AFTER = None
if config["run"]["name"] and not (_user.get("run") or {}).get("name"):
    NAMED_AFTER = naming_source(workflow.overwrite_configfiles)
if NAMED_AFTER and (_claimed := check_claim(RESULTS, NAMED_AFTER)):
    raise WorkflowError(f"run.name: {_claimed}")
LOGS = run_dir(config, "logs")
BENCHMARKS = run_dir(config, "benchmarks/out")


def check_storage_server():
    """A server ``bo.storage`` reached before any job runs (the ``onstart`` handler), since a
    job failing on it would have its finished outputs deleted by Snakemake."""
    url = config["bo"]["storage"]
    problem = url and connect_storage(url)
    if problem:
        raise WorkflowError(
            f"bo.storage: {problem}; fix: start the server or change bo.storage"
        )


onstart:
    check_storage_server()
    if NAMED_AFTER:
        claim_folder(RESULTS, NAMED_AFTER)


def result(path):
    """``path`` (wildcards allowed) in this run's results folder."""
    return f"{RESULTS}{path}"


def logfile(path):
    """``path`` in this run's logs folder."""
    return f"{LOGS}{path}"


def benchfile(path):
    """``path`` in this run's benchmark records."""
    return f"{BENCHMARKS}{path}"


DESIGNS = list(config["designs"])
# The designs the two-dot window pipeline (training set, SVM, studies, Fig. 1) applies to:
# all but 2D arrays and columns, which are solved (design, unit potentials) only so far.
WINDOW_DESIGNS = [d for d in DESIGNS if runs_window(config["designs"][d])]
# The others: tuned on their lattice (rule lattice_study), no SVM.
LATTICE_DESIGNS = [d for d in DESIGNS if on_lattice(config["designs"][d])]
# Every design with a Poisson solve: the configured ones plus the geometry variants,
# re-spaced copies and chains that the tables and chain studies need (validated above).
DESIGN_SPECS = all_designs(config)
QDLIB_VERSION = qdlib.__version__
# What every study and chain reads of the bo block: all but the studies themselves, so that
# changing one study does not rerun the others, and where the studies live (storage,
# heartbeat: the scripts read those from the config), so that moving them reruns nothing.
BO_SETTINGS = what_a_study_computes(config["bo"])
SVM_LABEL = config["labels"]["label"]
# What fitting the SVM reads of the svm block: the pitch check's sample count does not refit.
SVM_FIT = svm_slices(config)["svm"]
# What the training set reads of the config (qdlib.states.trainset.trainset_slices): the label
# criteria without the choice of SVM label (every label is stored, so choosing another one
# retrains the SVM but does not relabel), and the hubbard keys of the model label.
LABEL_CRITERIA = trainset_slices(config)["labels"]
MODEL_CHECK = trainset_slices(config)["hubbard"]


_POISSON_MB = {}


def poisson_job_request_mb(design, whole_box=False):
    """``mem_mb`` of a design's unit-potentials job (``whole_box``: solved again at h/2 and
    dz/2 over the whole box, as the Poisson convergence study does): its estimated peak
    (qdlib.electrostatics.memory.design_job_mb) and 20 % headroom."""
    if (design, whole_box) not in _POISSON_MB:
        poisson = config["poisson"]
        if whole_box:
            poisson = {**poisson, "richardson": True, "richardson_margin_nm": None}
        need = design_job_mb(config, design, poisson=poisson)
        _POISSON_MB[design, whole_box] = int(1.2 * need)
    return _POISSON_MB[design, whole_box]


def one_of(names):
    """A wildcard pattern matching exactly ``names`` (none: nothing)."""
    return "|".join(names) if names else "(?!)"


wildcard_constraints:
    design=one_of(DESIGN_SPECS),
    study="[A-Za-z][A-Za-z0-9]*",
    mode="penalty|constraint",
    seed="[0-9]+",
    shard="[0-9]+",


# The files a design kind is read from (keys of its config entry).
DESIGN_FILE_KEYS = {"image": ("image", "legend"), "gds": ("gds", "legend")}


def design_files(wildcards):
    """The image or GDSII layout and the legend of an image or gds design, so that editing
    them reruns the design."""
    spec = DESIGN_SPECS[wildcards.design]
    keys = DESIGN_FILE_KEYS.get(spec["kind"], ())
    return {key: str(resolve_path(spec[key])) for key in keys}


def tables(design):
    return config["designs"][design].get("tables") or {}


def pitch_knots(design):
    """Knot (nm) -> the design solved there, for a design whose pitch is its gates re-placed
    (empty otherwise: bo.pitch_method translation, or gates qdlib cannot re-place)."""
    if design not in config["designs"]:
        return {}  # a derived design (variant, re-placed copy, chain): solved as drawn
    return pitch_designs(design, config["designs"][design], config["bo"])


def stack_solves(wildcards):
    """Unit potentials and design records of a design's pitch knots, in order."""
    names = pitch_knots(wildcards.design).values()
    return {
        "units": [f"{RESULTS}{name}/unit_potentials.nc" for name in names],
        "designs": [f"{RESULTS}{name}/design.nc" for name in names],
    }


def stack_file(design):
    """The pitch stack of a design (rule pitch_stack)."""
    return f"{RESULTS}{design}/unit_potentials_vs_pitch.nc"


def stack_input(wildcards):
    """``{"stack": path}`` of a design with a pitch stack (its pitch is its gates re-placed),
    else empty (translation, or the pitch as drawn)."""
    return stack_input_of(wildcards.design)


def stack_input_of(design):
    return {"stack": stack_file(design)} if pitch_knots(design) else {}


def validation_units(wildcards):
    """Unit potentials of a model design re-solved at each validation pitch, in order."""
    pitches = validation_designs(wildcards.design, config["designs"][wildcards.design])
    return [f"{RESULTS}{name}/unit_potentials.nc" for name in pitches.values()]


def variant_units(wildcards):
    """Unit potentials of the geometry variants of a model design, in order."""
    variants = variant_designs(wildcards.design, config["designs"][wildcards.design])
    return [f"{RESULTS}{name}/unit_potentials.nc" for name in variants]


def variant_records(wildcards):
    """Design records (gates, stack) of the geometry variants, in the same order."""
    variants = variant_designs(wildcards.design, config["designs"][wildcards.design])
    return [f"{RESULTS}{name}/design.nc" for name in variants]


def svm_pitch_targets():
    """The SVM's check at the solved pitches of every two-dot design with a pitch stack."""
    if not config["svm"]["pitch_check_samples"]:
        return []
    return [f"{RESULTS}{d}/svm_vs_pitch.nc" for d in WINDOW_DESIGNS if pitch_knots(d)]


def hubbard_targets():
    """Table files of every design that configures them."""
    out = [
        f"{RESULTS}{name}/hubbard_lattice.nc"
        for name in DESIGNS
        if config["designs"][name].get("lattice_table")
    ]
    for name in DESIGNS:
        spec = tables(name)
        if not spec:
            continue
        out.append(f"{RESULTS}{name}/hubbard_vs_pitch.nc")
        if spec.get("barrier_V"):
            out.append(f"{RESULTS}{name}/hubbard_vs_barrier.nc")
            if config["manybody"] is not None:
                out.append(f"{RESULTS}{name}/manybody_vs_barrier.nc")
        if spec.get("validation_pitches_nm"):
            out.append(f"{RESULTS}{name}/hubbard_validation.nc")
        if spec.get("convergence_barrier_V"):
            out.append(f"{RESULTS}{name}/t_convergence.nc")
            if config["manybody"] is not None:
                out.append(f"{RESULTS}{name}/manybody_convergence.nc")
            if config["run"]["baselines"]:
                out.append(f"{RESULTS}{name}/poisson_convergence.nc")
    return out


def study_targets():
    """Dataset and summary of every configured study, per mode and seed."""
    out = []
    for name, study in config["bo"]["studies"].items():
        for mode in study["modes"]:
            for seed in study["seeds"]:
                stem = study_stem(RESULTS, study["design"], name, mode, seed)
                out += [f"{stem}.nc", f"{stem}.json"]
    return out


def study_config(wildcards):
    """A study's entry as its job reads it: without ``baseline``, which says which runs make
    the study, not what it computes (so making baselines reruns nothing)."""
    study = config["bo"]["studies"][wildcards.study]
    if study["design"] != wildcards.design:
        raise WorkflowError(
            f"study {wildcards.study!r} belongs to design {study['design']!r}"
        )
    return {key: value for key, value in study.items() if key != "baseline"}


def chain_svm_design(wildcards):
    """The two-dot design whose SVM and training set gate a chain."""
    return config["chains"][wildcards.chain]["svm_design"]


# Figures: inputs and targets of the figure rules.
def figure_study(design):
    """(study, mode, seed) a figure shows for a design: its first study (baselines last, so
    that `make baselines` leaves the figures as they are), penalty mode if the study runs it,
    first seed; None when the design has no study."""
    studies = sorted(
        config["bo"]["studies"].items(), key=lambda item: item[1]["baseline"]
    )
    for name, study in studies:
        if study["design"] == design:
            mode = "penalty" if "penalty" in study["modes"] else study["modes"][0]
            return name, mode, study["seeds"][0]
    return None


def figure_study_file(design):
    """The dataset of the study figure_study(design)."""
    name, mode, seed = figure_study(design)
    return f"{RESULTS}{design}/bo/{name}-{mode}-s{seed}.nc"


def lattice_figure_study(wildcards):
    """The summary (its simulator card) of the study figure_study(design) an array's lattice
    figure shows, as ``{"summary": path}``; empty for an array without a study."""
    if figure_study(wildcards.design) is None:
        return {}
    return {
        "summary": figure_study_file(wildcards.design).removesuffix(".nc") + ".json"
    }


def figure_svm_design():
    """The design of Fig. 2: the first model design (the paper's), else the first design."""
    models = [d for d in WINDOW_DESIGNS if config["designs"][d]["kind"] == "model"]
    return (models or WINDOW_DESIGNS)[0]


def figure_bo_designs():
    """Two-dot designs with a study, model designs first (Fig. 5 uses the first, Fig. 6
    all); an array's study is drawn on its lattice figure."""
    with_study = [d for d in WINDOW_DESIGNS if figure_study(d) is not None]
    return sorted(with_study, key=lambda d: config["designs"][d]["kind"] != "model")


def figure_table_designs(key):
    """Designs whose tables configure ``key`` (``pitches_nm``, ``barrier_V``...)."""
    return [d for d in DESIGNS if tables(d).get(key)]


def window_studies():
    """The configured studies of two-dot designs, by name: those the samplers compare."""
    return {
        name: study
        for name, study in config["bo"]["studies"].items()
        if study["design"] in WINDOW_DESIGNS
    }


def figure_sampler_configs():
    """Distinct sampler-mode pairs of the two-dot studies."""
    return {
        (study["sampler"], mode)
        for study in window_studies().values()
        for mode in study["modes"]
    }


def figure_study_summaries():
    """Summary JSON of every two-dot study, mode and seed."""
    return [
        f"{RESULTS}{study['design']}/bo/{name}-{mode}-s{seed}.json"
        for name, study in window_studies().items()
        for mode in study["modes"]
        for seed in study["seeds"]
    ]


def figure_t_target(design):
    """Target |t| (meV) of the study figure_study(design)."""
    return config["bo"]["studies"][figure_study(design)[0]]["t_target_meV"]


def fig2_inputs(wildcards):
    """Files of the SVM design that Fig. 2 draws."""
    design = figure_svm_design()
    files = {
        "design": "design.nc",
        "unit": "unit_potentials.nc",
        "trainset": "trainset.nc",
        "svm": "svm.joblib",
        "metrics": "svm_metrics.json",
        "learning": "learning_curve.nc",
    }
    return {key: f"{RESULTS}{design}/{name}" for key, name in files.items()}


def fig5_inputs(wildcards):
    """Study, unit potentials, design and SVM of the first design with a study (Fig. 5)."""
    design = figure_bo_designs()[0]
    return stack_input_of(design) | {
        "study": figure_study_file(design),
        "unit": f"{RESULTS}{design}/unit_potentials.nc",
        "design": f"{RESULTS}{design}/design.nc",
        "svm": f"{RESULTS}{design}/svm.joblib",
    }


def figure_chain():
    """Name of the chain of Fig. 8: the first configured."""
    return next(iter(config["chains"]))


def fig8_inputs(wildcards):
    """The chain of Fig. 8: its trials, unit potentials and design."""
    files = {
        "chain": "chain_bo.nc",
        "unit": "unit_potentials.nc",
        "design": "design.nc",
    }
    return {key: f"{RESULTS}{figure_chain()}/{name}" for key, name in files.items()}


def manybody_figure_picks():
    """(title, summary JSON) of every pick the many-body figure shows: each design's figure
    study (two-dot designs and arrays), then each chain; empty without manybody."""
    if config["manybody"] is None:
        return []
    out = []
    for design in DESIGNS:
        if figure_study(design) is not None:
            name, mode, seed = figure_study(design)
            path = figure_study_file(design).removesuffix(".nc") + ".json"
            out.append((f"{design}: {name}-{mode}-s{seed}", path))
    for name, chain in config["chains"].items():
        out.append((f"chain {name}", f"{RESULTS}{name}/chain_bo.json"))
    return out


def figure_targets():
    """The figures this config can make, for `rule all`."""
    out = []
    if WINDOW_DESIGNS:
        out += [result("figures/fig1.png"), result("figures/fig2.png")]
    if figure_table_designs("pitches_nm"):
        out.append(result("figures/fig3.png"))
    out.append(result("figures/fig4a.png"))
    if figure_bo_designs():
        out += [result("figures/fig5.png"), result("figures/fig6.png")]
    if config["chains"]:
        out.append(result("figures/fig8.png"))
    if figure_table_designs("validation_pitches_nm"):
        out.append(result("figures/validation.png"))
    if len(figure_sampler_configs()) > 1:
        out.append(result("figures/samplers.png"))
    if manybody_figure_picks():
        out.append(result("figures/manybody.png"))
    out += [
        result(f"figures/lattice_{name}.png")
        for name in DESIGNS
        if config["designs"][name].get("lattice_table")
    ]
    return out
