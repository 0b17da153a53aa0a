"""``qdlib`` command line: validate a config, or run one study outside Snakemake.

    qdlib validate config/config.yaml [--print]
    qdlib tune config/config.yaml --study model --mode penalty --seed 0

``tune`` reads the unit potentials, design and SVM that the workflow wrote under
``--results`` (run ``make run`` or ``snakemake results/<design>/svm.joblib`` first), shows a
progress bar, resumes from the study's SQLite file if it exists, and prints the summary.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qdlib.config import ConfigError, load


def _validate(args: argparse.Namespace) -> int:
    config = load(args.config)
    if args.print:
        import yaml

        print(yaml.safe_dump(config, sort_keys=False), end="")
    else:
        print(f"{args.config}: valid")
    return 0


def load_study_inputs(config: Mapping[str, Any], study: str, results: str | Path):
    """The workflow outputs behind ``bo.studies[study]`` under ``results``.

    Raises ``KeyError`` for an unknown study and ``FileNotFoundError`` naming the missing
    files and the command that makes them.
    """
    from qdlib.tuning.studies import StudyInputs

    studies = config["bo"]["studies"]
    if study not in studies:
        raise KeyError(f"no study {study!r} in the config; studies are {list(studies)}")
    folder = Path(results) / studies[study]["design"]
    files = {
        "unit": folder / "unit_potentials.nc",
        "design": folder / "design.nc",
        "svm_model": folder / "svm.joblib",
        "trainset": folder / "trainset.nc",
    }
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"missing {missing}: run `snakemake --cores 2 {folder}/svm.joblib` (or make run) first"
        )
    return StudyInputs.read(**files)


def _tune(args: argparse.Namespace) -> int:
    from qdlib import io
    from qdlib.hubbard import HubbardSettings
    from qdlib.material import Material
    from qdlib.tuning.studies import study_stem, tune_study

    config = load(args.config)
    inputs = load_study_inputs(config, args.study, args.results)
    study = config["bo"]["studies"][args.study]
    if args.n_trials is not None:
        study["n_trials"] = args.n_trials
    stem = study_stem(args.results, study["design"], args.study, args.mode, args.seed)
    _, dataset, summary = tune_study(
        inputs,
        name=args.study,
        study=study,
        bo=config["bo"],
        bounds_V=config["trainset"]["bounds_V"],
        label=config["labels"]["label"],
        hubbard=HubbardSettings.from_config(config["hubbard"]),
        material=Material.from_config(config["material"]),
        mode=args.mode,
        seed=args.seed,
        storage=stem.with_suffix(".db"),
        progress=True,
    )
    io.save(dataset, stem.with_suffix(".nc"))
    io.save_json(summary, stem.with_suffix(".json"))
    print(json.dumps(summary["selected"], indent=2, default=str))
    return 0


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
    p.set_defaults(func=_validate)
    p = sub.add_parser("tune", help="run (or resume) one BO study of a config")
    p.add_argument("config")
    p.add_argument("--study", required=True, help="a name under bo.studies")
    p.add_argument("--mode", choices=["penalty", "constraint"], default="penalty")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-trials", type=int, default=None, help="override the study's n_trials")
    p.add_argument("--results", default="results", help="the workflow's results folder")
    p.set_defaults(func=_tune)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError, ValueError, KeyError) as err:
        print(f"qdlib: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
