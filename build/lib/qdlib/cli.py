"""``qdlib`` command line: validate a config, or run one study outside Snakemake.

    qdlib validate config/config.yaml [--print] [--connect]
    qdlib tune config/config.yaml --study model --mode penalty --seed 0

``tune`` reads the unit potentials, design and SVM that the workflow wrote under
``--results`` (the hint names the ``snakemake`` command that makes them), shows a progress
bar, resumes from the study's SQLite file if it exists, and prints the summary. It refuses,
with one line on stderr and exit code 2, before it writes anything: inputs whose provenance
shows another config (:mod:`qdlib.tuning.input_provenance`); a ``bo.storage`` server that
cannot be reached; results (``{study}-{mode}-s{seed}.nc``) whose provenance shows another
config or other inputs; a study database made with other settings or inputs (the workflow's
rules set such a database aside instead, see :mod:`qdlib.tuning.engine`). Trial counts and
the tolerances may differ: ``--n-trials`` extends a study; a count at or below the trials
done changes nothing, and says so.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qdlib.config import PROJECT_ROOT, ConfigError, design_hubbard, load, run_dir
from qdlib.io import CorruptFileError

MAX_SEED = 2**32 - 1  # NumPy's and Optuna's samplers take 32-bit seeds


def _validate(args: argparse.Namespace) -> int:
    from qdlib.electrostatics.memory import memory_warnings

    config = load(args.config)
    if args.connect:
        _check_storage(config["bo"]["storage"])
    for line in memory_warnings(config):
        print(f"qdlib: warning: {line}", file=sys.stderr)
    if args.print:
        import yaml

        print(yaml.safe_dump(config, sort_keys=False), end="")
    else:
        print(f"{args.config}: valid")
    return 0


def study_files(
    config: Mapping[str, Any],
    study: str,
    results: str | Path,
    *,
    configfile: str | Path | None = None,
) -> dict[str, Path]:
    """The workflow outputs behind ``bo.studies[study]`` under ``results``, by
    :meth:`~qdlib.tuning.studies.StudyInputs.read` keyword (for a study of an array on its
    lattice, :meth:`~qdlib.tuning.studies.LatticeInputs.read`'s).

    Raises ``KeyError`` for an unknown study and ``FileNotFoundError`` naming the missing
    files and the ``snakemake`` command (with ``--configfile configfile``) that makes them.
    """
    studies = config["bo"]["studies"]
    if study not in studies:
        raise KeyError(f"no study {study!r} in the config; studies are {list(studies)}")
    design = studies[study]["design"]
    folder = Path(results) / design
    files = {"unit": folder / "unit_potentials.nc", "design": folder / "design.nc"}
    if _on_lattice(config, design):
        files["table"] = folder / "hubbard_lattice.nc"
    else:
        files |= {"svm_model": folder / "svm.joblib", "trainset": folder / "trainset.nc"}
        if _has_stack(config, design):
            files["stack"] = folder / "unit_potentials_vs_pitch.nc"
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"missing {', '.join(missing)}: {_make_hint(config, study, results, configfile)}"
        )
    return files


def _make_hint(
    config: Mapping[str, Any], study: str, results: str | Path, configfile: str | Path | None
) -> str:
    """The command that makes a study's inputs, as it works from the current folder."""
    from qdlib.layouts.design import all_designs

    design = config["bo"]["studies"][study]["design"]
    if design not in all_designs(config):  # validated configs never get here
        return f"bo.studies.{study}.design {design!r} is not a design of the config; fix it"
    given = Path(results).absolute()
    # The rules write under results/ (results/{run.name}/) of Snakemake's working folder.
    prefix = Path(run_dir(config))
    n_up = len(prefix.parts)
    at_prefix = given.parts[-n_up:] == prefix.parts
    workdir = Path(*given.parts[:-n_up]) if at_prefix else given
    here = Path.cwd().absolute()
    snakemake = ["snakemake"] if shutil.which("snakemake") else [sys.executable, "-m", "snakemake"]
    # The target first: --configfile takes every word after it.
    last = ["hubbard_lattice.nc"] if _on_lattice(config, design) else ["svm.joblib"]
    if _has_stack(config, design):
        last.append("unit_potentials_vs_pitch.nc")
    cmd = [*snakemake, *(f"{prefix}/{design}/{name}" for name in last), "--cores", "2"]
    config_arg = "<your config>" if configfile is None else str(configfile)
    if workdir != here or not (here / "Snakefile").is_file():
        cmd += ["--snakefile", str(PROJECT_ROOT / "Snakefile"), "--directory", str(workdir)]
        if configfile is not None:
            config_arg = str(Path(configfile).absolute())
    cmd += ["--configfile", config_arg]
    fresh = workdir / prefix
    then = "rerun" if fresh == given else f"rerun with --results {fresh}"
    return f"make them with `{shlex.join(cmd)}`, then {then}"


def _has_stack(config: Mapping[str, Any], design: str) -> bool:
    from qdlib.layouts.design import pitch_designs

    spec = config["designs"].get(design)
    return spec is not None and bool(pitch_designs(design, spec, config["bo"]))


def _on_lattice(config: Mapping[str, Any], design: str) -> bool:
    from qdlib.layouts.design import on_lattice

    return design in config["designs"] and on_lattice(config["designs"][design])


def load_study_inputs(
    config: Mapping[str, Any],
    study: str,
    results: str | Path,
    *,
    configfile: str | Path | None = None,
):
    """The workflow outputs behind ``bo.studies[study]`` under ``results``, read
    (:func:`study_files` checks and names them; an array's lattice inputs for its study)."""
    from qdlib.tuning.studies import read_inputs

    return read_inputs(study_files(config, study, results, configfile=configfile))


class Refusal(Exception):
    """``qdlib tune`` will not run: the message is the one line it prints."""


def _check_storage(url: str | None) -> None:
    """Refuse a server ``bo.storage`` that cannot be reached (connecting writes nothing; the
    config check has judged the URL itself)."""
    from qdlib.tuning.storage import connect_storage

    problem = url and connect_storage(url)
    if problem:
        raise Refusal(f"bo.storage: {problem}; fix: start the server, or change bo.storage "
                      "(null: one SQLite file per study)")


def _check_inputs(
    files: Mapping[str, Path], config: Mapping[str, Any], study: str, results: str | Path,
    configfile: str | Path,
) -> None:
    """Refuse input files whose provenance shows another config (another grid, layer stack,
    voltage box, ...: :func:`qdlib.tuning.input_provenance.first_difference`)."""
    from qdlib import io
    from qdlib.tuning.input_provenance import first_difference

    found = first_difference(files, config, config["bo"]["studies"][study]["design"])
    if found is not None:
        path, key, values = found
        raise Refusal(
            f"{path} was made by another config ({io.describe_differences({key: values})}): "
            f"{_make_hint(config, study, results, configfile)}"
        )


def _check_named_after(config: Mapping[str, Any], configfile: str, results: str | Path) -> None:
    """Refuse a run named after ``configfile`` whose folder holds another file's run of the
    same name (:func:`qdlib.run_checks.check_claim`)."""
    from qdlib.config import naming_source, read
    from qdlib.run_checks import check_claim

    if not config["run"]["name"] or (read(configfile).get("run") or {}).get("name"):
        return
    source = naming_source([configfile])
    problem = source and check_claim(results, source)
    if problem:
        raise Refusal(f"run.name: {problem}")


def _trials_done(stem: Path) -> int | None:
    """The trials of the study's results ``stem.nc`` (None: none written yet)."""
    from qdlib import io

    nc = stem.with_suffix(".nc")
    return io.load(nc).sizes["trial"] if nc.is_file() else None


def _check_results(stem: Path, provenance: str, *, local_db: bool) -> None:
    """Refuse to overwrite ``stem.nc`` (and its ``.json``, ``.db``) made by another config."""
    from qdlib import io
    from qdlib.tuning.studies import provenance_differences

    nc = stem.with_suffix(".nc")
    if not nc.is_file():
        return
    diff = provenance_differences(io.read_attrs(nc).get("provenance"), provenance)
    if not diff:
        return
    old = [nc, stem.with_suffix(".json")] + ([stem.with_suffix(".db")] if local_db else [])
    raise Refusal(
        f"{nc} was made by another config or on other inputs "
        f"({io.describe_differences(diff)}); rerun with the config that made it, or start "
        f"afresh: rm {shlex.join(str(p) for p in old if p.exists())}"
    )


def _tune(args: argparse.Namespace) -> int:
    from qdlib import io
    from qdlib.hubbard.certificate import ManyBodySettings
    from qdlib.material import Material
    from qdlib.states.sites import HubbardSettings
    from qdlib.tuning.settings import BOSettings, StudySpec
    from qdlib.tuning.studies import (
        LATTICE_LABEL,
        StudyContext,
        file_digests,
        read_inputs,
        study_inputs,
        study_provenance,
        study_stem,
        tune,
    )

    config = load(args.config)
    if args.results is None:
        args.results = run_dir(config)
    _check_named_after(config, args.config, args.results)
    files = study_files(config, args.study, args.results, configfile=args.config)
    _check_inputs(files, config, args.study, args.results, args.config)
    _check_storage(config["bo"]["storage"])
    study = config["bo"]["studies"][args.study]
    if args.n_trials is not None:
        study["n_trials"] = args.n_trials
    stem = study_stem(args.results, study["design"], args.study, args.mode, args.seed)
    lattice = "table" in files
    settings = {
        "study": study,
        "bo": config["bo"],
        "bounds_V": config["trainset"]["bounds_V"],
        "label": LATTICE_LABEL if lattice else config["labels"]["label"],
        "mode": args.mode,
        "seed": args.seed,
    }
    hubbard = HubbardSettings.from_config(design_hubbard(config, study["design"]))
    context = StudyContext(
        bounds_V=settings["bounds_V"],
        hubbard=hubbard,
        material=Material.from_config(config["material"]),
        storage=stem.with_suffix(".db"),
        label=settings["label"],
        progress=True,
        manybody=ManyBodySettings.from_config(config["manybody"]),
    )
    spec, bo = StudySpec.from_config(args.study, study), BOSettings.from_config(config["bo"])
    record = study_inputs(file_digests(files), spec, context)
    _check_results(
        stem, study_provenance(record, **settings), local_db=not config["bo"]["storage"]
    )
    done, wanted = _trials_done(stem), spec.trials(bo)
    if done is not None and done >= wanted:
        print(f"qdlib: {stem.with_suffix('.nc')} holds {done} trials, at least the {wanted} "
              f"asked: nothing to do (give --n-trials above {done} to extend it)",
              file=sys.stderr)
        return 0
    _, dataset, summary = tune(
        read_inputs(files),
        spec=spec,
        bo=bo,
        context=context,
        mode=args.mode,
        seed=args.seed,
    )
    io.save(dataset, stem.with_suffix(".nc"))
    io.save_json(summary, stem.with_suffix(".json"))
    print(json.dumps(summary["selected"], indent=2, default=str))
    return 0


def _at_least(low: int, high: int | None = None):
    """An argparse type: an integer in ``[low, high]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            bound = f">= {low}" if high is None else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"must be an integer {bound}, got {text!r}")
        return value

    return parse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="qdlib", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser(
        "validate",
        help="check a config file: config/schema.yaml, then every rule across keys, gate names "
        "and files (the Snakefile runs the same checks before any job)",
    )
    p.add_argument("config")
    p.add_argument(
        "--print", action="store_true",
        help="print the effective config (the file over config/config.yaml, defaults filled in)",
    )
    p.add_argument(
        "--connect", action="store_true",
        help="also connect to a server bo.storage (nothing is written)",
    )
    p.set_defaults(func=_validate)
    p = sub.add_parser("tune", help="run (or resume) one BO study of a config")
    p.add_argument("config")
    p.add_argument("--study", required=True, help="a name under bo.studies")
    p.add_argument("--mode", choices=["penalty", "constraint"], default="penalty")
    p.add_argument("--seed", type=_at_least(0, MAX_SEED), default=0, help="sampler seed, >= 0")
    p.add_argument(
        "--n-trials",
        type=_at_least(1),
        default=None,
        help="total COMPLETE trials, >= 1 (default: the study's n_trials); more extends it",
    )
    p.add_argument(
        "--results",
        default=None,
        help="the workflow's results folder (default: results/, or results/{run.name}/)",
    )
    p.set_defaults(func=_tune)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        again = "; rerun the same command to resume" if args.command == "tune" else ""
        print(f"qdlib: interrupted{again}", file=sys.stderr)
        return 130
    except (ConfigError, FileNotFoundError, ValueError, KeyError, Refusal,
            CorruptFileError) as err:
        text = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"qdlib: {text}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
