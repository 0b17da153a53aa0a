"""The results page of a run: ``results/summary.md``, written from the files the run produced.

Nothing on the page is typed by hand: each section is a Markdown table built from one kind of
result file, and a section whose files the run did not make (a config without studies, chains,
validation pitches or ``make baselines``) is left out. :func:`results_page` assembles the page;
every other public function builds one table from data already loaded (``*_table``) or loads
it (``read_*``), so each can be tested on small synthetic inputs.

Sections, in order: the header (date, git commit of the code, config files, run name), the BO
studies (``bo_summary.json`` and the per-seed ``{design}/bo/{study}-{mode}-s{seed}.json``), the
picks' simulator cards (``card`` of each study JSON and ``{chain}/chain_bo.json``), the SVM
metrics (``{design}/svm_metrics.json``), the pitch validation
(``{design}/hubbard_validation.nc``), the SVM against the pitch (``{design}/svm_vs_pitch.nc``),
the Poisson convergence (``{design}/poisson_convergence.nc``) and the job times (Snakemake's
benchmark TSV files, summed per kind of rule).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from qdlib import io
from qdlib.report.format import (
    MISSING,
    duration,
    fmt,
    is_missing,
    markdown_table,
    percent,
    values_text,
)
from qdlib.report.run_files import StudyFile, job_times, per_design, read_json, read_study_files

__all__ = [
    "card_table",
    "header",
    "job_times_table",
    "poisson_convergence_table",
    "results_page",
    "study_table",
    "svm_pitch_table",
    "svm_table",
    "validation_table",
]


# Formatting ---------------------------------------------------------------------------------


# Loading --------------------------------------------------------------------------------------


# The header ------------------------------------------------------------------------------------


def _commit_text(commit: str) -> str:
    """``commit`` with its hash in backticks: ``"`abc...` (dirty: ...)"``."""
    if commit == "unknown":
        return commit
    sha, _, rest = commit.partition(" ")
    return f"`{sha}` {rest}".rstrip()


def header(*, commit: str, date: str, configs: Sequence[str], run_name: str | None) -> str:
    """The page's title and what the run was.

    Parameters
    ----------
    commit
        :func:`qdlib.report.run_files.code_commit` of the workflow's source.
    date
        When the page was written.
    configs
        The ``--configfile`` files, in order (none: the default config).
    run_name
        ``run.name`` (None or empty: the unnamed run, in ``results/``).

    Returns
    -------
    str
    """
    from qdlib import __version__

    config_text = ", ".join(f"`{c}`" for c in configs) or "`config/config.yaml` (the default)"
    lines = [
        "# Results of the run",
        "",
        "Written by the workflow's rule `results_page` from the run's own files; nothing here"
        " is typed by hand.",
        "",
        f"- date: {date}",
        f"- code: git commit {_commit_text(commit)}",
        f"- qdlib version: {__version__}",
        f"- config: {config_text}",
        f"- run name: `{run_name}`" if run_name else "- run name: none (results in `results/`)",
    ]
    return "\n".join(lines) + "\n"


# Tables -----------------------------------------------------------------------------------------


def study_table(rows: Sequence[Mapping[str, Any]], studies: Sequence[StudyFile]) -> str:
    """The BO studies, seeds pooled: the rows of every study, sampler and mode.

    Parameters
    ----------
    rows
        ``bo_summary.json`` (:func:`qdlib.tuning.results.studies_table`): one row per study,
        sampler and mode.
    studies
        The per-seed summaries (:func:`read_study_files`): the design and the trials used.

    Returns
    -------
    str
        One line per row: study, design, sampler, mode, seeds on target / seeds, median and
        per-seed trials to target, per-seed trials used, median |t/t~ - 1| and U error of the
        picks, trials with no valid model.
    """
    by_name = {(s.study, s.mode, s.seed): s for s in studies}
    cells = []
    for row in rows:
        seeds = [int(k) for k in row["seeds"]]
        members = [by_name.get((row["study"], row["mode"], k)) for k in seeds]
        designs = sorted({m.design for m in members if m is not None})
        used = [None if m is None else m.summary.get("trials_used") for m in members]
        cells.append([
            str(row["study"]),
            ", ".join(designs) or MISSING,
            str(row["sampler"]),
            str(row["mode"]),
            f"{row['reached']}/{len(seeds)}",
            fmt(row.get("median_trials")),
            values_text(row.get("trials")),
            values_text(used),
            percent(row.get("median_error")),
            percent(row.get("median_U_error")),
            fmt(row.get("invalid")),
        ])
    return markdown_table(
        ["study", "design", "sampler", "mode", "on target", "median trials to target",
         "trials to target (per seed)", "trials used (per seed)", "median t error",
         "median U error", "invalid trials"],
        cells,
    )


def card_table(cards: Sequence[tuple[str, str, Mapping[str, Any] | None]]) -> str:
    """The simulator card of each pick (:mod:`qdlib.tuning.card`).

    Parameters
    ----------
    cards
        ``(pick, design, card)``: the pick's name (``{study}-{mode}-s{seed}`` or the chain's),
        its design and its card (None: no accepted trial).

    Returns
    -------
    str
        One line per pick: pitch (nm, and how it is realised), ``t``, ``U``, screened ``U``,
        ``J`` (meV, per bond or dot), detuning (meV), the smallest projection weight, whether
        the pick meets every target, and the gate voltages (V).
    """
    cells = []
    for pick, design, card in cards:
        if card is None:
            cells.append([pick, design, "no accepted trial", *[MISSING] * 8])
            continue
        voltages = ", ".join(f"{g} {fmt(v)}" for g, v in (card.get("voltages_V") or {}).items())
        weights = [w for w in card.get("projection_weight") or [] if not is_missing(w)]
        pitch = values_text(card.get("pitch_nm"), collapse=True)
        if card.get("pitch_method"):
            pitch += f" ({card['pitch_method']})"
        cells.append([
            pick,
            design,
            pitch,
            values_text(card.get("t_meV")),
            values_text(card.get("U_meV")),
            values_text(card.get("U_screened_meV")),
            values_text(card.get("J_meV")),
            fmt(card.get("detuning_meV"), 3),
            fmt(min(weights), 3) if weights else MISSING,
            fmt(card.get("meets_targets")),
            voltages or MISSING,
        ])
    return markdown_table(
        ["pick", "design", "pitch (nm)", "t (meV)", "U (meV)", "U screened (meV)", "J (meV)",
         "detuning (meV)", "min projection weight", "meets targets", "voltages (V)"],
        cells,
    )


def svm_table(metrics: Mapping[str, Mapping[str, Any]]) -> str:
    """The SVM filter's held-out scores per design (``svm_metrics.json``).

    Parameters
    ----------
    metrics
        ``{design: metrics}``.

    Returns
    -------
    str
        One line per design: label, accuracy, rejection success, acceptance success,
        precision, balanced accuracy (percent), true and predicted accepted fractions, the
        chosen ``C`` and ``gamma``, training and test sizes.
    """
    cells = []
    for design, m in metrics.items():
        cells.append([
            design,
            str(m.get("label", MISSING)),
            percent(m.get("accuracy")),
            percent(m.get("rejection_success")),
            percent(m.get("acceptance_success")),
            percent(m.get("precision")),
            percent(m.get("balanced_accuracy")),
            f"{percent(m.get('true_accepted_fraction'))} / {percent(m.get('accepted_fraction'))}",
            fmt(m.get("C"), 3),
            fmt(m.get("gamma"), 3),
            f"{fmt(m.get('n_train'))} / {fmt(m.get('n_test'))}",
        ])
    return markdown_table(
        ["design", "label", "accuracy", "rejection success", "acceptance success", "precision",
         "balanced accuracy", "accepted (true / SVM)", "C", "gamma", "train / test"],
        cells,
    )


def _coord_text(value: Any) -> str:
    return fmt(value.item() if hasattr(value, "item") else value)


def validation_table(tables: Mapping[str, xr.Dataset]) -> str:
    """Pitch methods against the design re-solved at each validation pitch
    (``hubbard_validation.nc``).

    Parameters
    ----------
    tables
        ``{design: dataset}`` with ``t_rel_error`` (compared, pitch, bond) and ``t``
        (realisation, source, pitch, bond).

    Returns
    -------
    str
        One table per design, a column per pitch: ``|t|`` of the re-placed gates (meV, in the
        source the errors are measured in), then ``t / t_replaced - 1`` of each other method
        (bonds separated by commas; ``MISSING``: no model).
    """
    parts = []
    for design, ds in tables.items():
        pitches = ds["pitch"].values
        rows = []
        if "t" in ds and "replaced" in ds["realisation"].values:
            t = ds["t"].sel(realisation="replaced")
            if "source" in t.dims:
                source = str(ds.attrs.get("error_method", t["source"].values[0]))
                t = t.sel(source=source)
            rows.append(["|t| replaced (meV)",
                         *[values_text(np.abs(t.sel(pitch=p).values)) for p in pitches]])
        for method in ds["compared"].values:
            err = ds["t_rel_error"].sel(compared=method)
            rows.append([
                f"{method}: t error",
                *[", ".join(percent(e, signed=True) for e in np.ravel(err.sel(pitch=p).values))
                  for p in pitches],
            ])
        columns = ["pitch (nm)", *[_coord_text(p) for p in pitches]]
        parts.append(f"**{design}**\n\n" + markdown_table(columns, rows))
    return "\n".join(parts)


def svm_pitch_table(tables: Mapping[str, xr.Dataset]) -> str:
    """The nominal SVM against labels at each solved pitch (``svm_vs_pitch.nc``).

    Parameters
    ----------
    tables
        ``{design: dataset}`` with ``accuracy``, ``recall``, ``rejection_success``,
        ``precision``, ``accepted_fraction`` (pitch).

    Returns
    -------
    str
        One line per design and pitch, scores in percent.
    """
    names = ["accuracy", "recall", "rejection_success", "precision", "accepted_fraction"]
    cells = []
    for design, ds in tables.items():
        for p in ds["pitch"].values:
            at = ds.sel(pitch=p)
            cells.append([
                design, _coord_text(p),
                *[percent(at[n].item()) if n in ds else MISSING for n in names],
            ])
    return markdown_table(
        ["design", "pitch (nm)", "accuracy", "acceptance success (recall)", "rejection success",
         "precision", "accepted fraction"],
        cells,
    )


def poisson_convergence_table(tables: Mapping[str, xr.Dataset]) -> str:
    """``t`` against the Poisson grid's spacings (``poisson_convergence.nc``).

    Parameters
    ----------
    tables
        ``{design: dataset}`` with ``t_reference`` (case), ``t_rel_error`` (case, setting)
        and, where present, ``barrier_voltage``, ``t_patch_rel_error`` and
        ``t_richardson_rel_error`` (case).

    Returns
    -------
    str
        One table per design, one line per operating point: the barrier voltage, the
        extrapolated ``t_reference`` (meV), the error of each grid setting and of the
        Richardson-extrapolated unit potentials (on the patch, over the whole box).
    """
    parts = []
    for design, ds in tables.items():
        settings = [str(s) for s in ds["setting"].values]
        extra = [(n, label) for n, label in (
            ("t_patch_rel_error", "patch Richardson"),
            ("t_richardson_rel_error", "whole-box Richardson"),
        ) if n in ds]
        rows = []
        for case in ds["case"].values:
            at = ds.sel(case=case)
            barrier = fmt(at["barrier_voltage"].item()) if "barrier_voltage" in ds else MISSING
            rows.append([
                _coord_text(case), barrier, fmt(at["t_reference"].item()),
                *[percent(at["t_rel_error"].sel(setting=s).item(), signed=True)
                  for s in settings],
                *[percent(at[n].item(), signed=True) for n, _ in extra],
            ])
        columns = ["case", "barrier (V)", "t reference (meV)",
                   *[f"{s}: t error" for s in settings],
                   *[f"{label}: t error" for _, label in extra]]
        parts.append(f"**{design}**\n\n" + markdown_table(columns, rows))
    return "\n".join(parts)


# Job times ----------------------------------------------------------------------------------------


def job_times_table(times: Mapping[str, tuple[int, float, float]]) -> str:
    """:func:`job_times` as a table, with the total.

    Parameters
    ----------
    times
        ``{kind: (jobs, total seconds, longest seconds)}``.

    Returns
    -------
    str
        One line per kind (jobs, summed wall time, longest job) and a last line with the
        total; summed over jobs, so more than the elapsed time of a run on several cores.
    """
    cells = [[kind, str(n), duration(total), duration(longest)]
             for kind, (n, total, longest) in times.items()]
    if times:
        cells.append([
            "**total**",
            str(sum(n for n, _, _ in times.values())),
            duration(sum(total for _, total, _ in times.values())),
            duration(max(longest for _, _, longest in times.values())),
        ])
    return markdown_table(["rule kind", "jobs", "wall time (summed)", "longest job"], cells)


# The page ---------------------------------------------------------------------------------------


def many_body_table(cards: Sequence[tuple[str, str, Mapping[str, Any] | None]]) -> str:
    """The many-body certificate of each pick (the card's ``many_body`` block).

    One line per pick with a certificate: the model its targets were on, carriers and CI
    orbitals, ``J`` and the charge gap of the device against the card's model (meV), the
    effective model's ``t``, ``U``, ``V`` (meV), the fit's rms miss, and whether a one-band
    model holds (else why not).
    """
    cells = []
    for pick, design, card in cards:
        block = None if card is None else card.get("many_body")
        if block is None:
            continue
        eff = block["effective"]
        cells.append([
            pick, design, str(card.get("targets_on", "card")),
            f"{block['n_electrons']} in {block['n_orbitals']}",
            fmt(block["J_meV"], 4), fmt(block["card"]["J_meV"], 4),
            fmt(block["charge_gap_meV"], 3), fmt(block["card"]["charge_gap_meV"], 3),
            values_text(eff["t_meV"]), values_text(eff["U_meV"]), values_text(eff["V_meV"]),
            fmt(eff["residual_meV"], 2),
            "yes" if block["one_band_holds"] else f"no: {block['one_band_reason']}",
        ])
    return markdown_table(
        ["pick", "design", "targets on", "carriers in orbitals", "J device", "J card",
         "charge gap device", "charge gap card", "t effective", "U effective",
         "V effective", "fit rms (meV)", "one-band model"],
        cells,
    )


def results_page(
    results_dir: str | Path,
    benchmarks_dir: str | Path,
    *,
    commit: str,
    date: str,
    configs: Sequence[str],
    run_name: str | None,
    names: Iterable[str] | None = None,
) -> str:
    """The Markdown page of a run, from the files in its results and benchmark folders.

    Parameters
    ----------
    results_dir
        The run's results folder (``results/`` or ``results/{run.name}/``).
    benchmarks_dir
        Its benchmark records (``benchmarks/out/``, ``benchmarks/out/{run.name}/``).
    commit
        :func:`qdlib.report.run_files.code_commit` of the code that ran.
    date
        When the page is written.
    configs
        The config files of the run, in order.
    run_name
        ``run.name`` (None: the unnamed run).
    names
        The run's designs and chains (default: every folder found): files of another
        config's designs left in the same folder are not shown.

    Returns
    -------
    str
        The header, then a section per kind of result file present.
    """
    results_dir = Path(results_dir)
    names = None if names is None else list(names)
    sections = [header(commit=commit, date=date, configs=configs, run_name=run_name)]

    studies = read_study_files(results_dir, names)
    rows = read_json(results_dir / "bo_summary.json")
    if rows is not None:
        # The studies of the run are the summary's: older seeds or studies left in the
        # folder by another config are not on the page.
        wanted = {(r["study"], r["mode"], int(k)) for r in rows for k in r["seeds"]}
        studies = [s for s in studies if (s.study, s.mode, s.seed) in wanted]
        if rows:
            sections.append(
                "## BO studies\n\nSeeds pooled per study, sampler and mode (`bo_summary.json`);"
                " on target: every target met at once on a valid model; t error: the pick's"
                " worst bond |t/t~ - 1|.\n\n" + study_table(rows, studies)
            )
    cards = [(s.name, s.design, s.summary.get("card")) for s in studies]
    for chain, path in per_design(results_dir, "chain_bo.json", names).items():
        cards.append((chain, chain, json.loads(path.read_text()).get("card")))
    if cards:
        sections.append(
            "## Picks (simulator cards)\n\nThe `card` of each study seed's and chain's JSON:"
            " the model recomputed at the pick; t and J per bond, U per dot.\n\n"
            + card_table(cards)
        )
    certified = many_body_table(cards)
    if any(card and card.get("many_body") for _, _, card in cards):
        sections.append(
            "## Many-body certificates\n\nFull CI of each pick's carriers (`many_body` of its"
            " card): the device's exchange J and first charge excitation against the card's"
            " Hubbard model's (meV), the effective one-band model fitted to the device's"
            " levels, and whether a one-band model holds. A study whose targets are on the"
            " effective model counts only certified trials on target.\n\n" + certified
        )
    metrics = {d: json.loads(p.read_text())
               for d, p in per_design(results_dir, "svm_metrics.json", names).items()}
    if metrics:
        sections.append("## SVM filter\n\nHeld-out scores (`svm_metrics.json`).\n\n"
                        + svm_table(metrics))
    netcdf = {
        "hubbard_validation.nc": (
            "## Pitch validation\n\nEach pitch method against the design re-solved with its"
            " gates re-placed (`hubbard_validation.nc`): t / t_replaced - 1.\n\n",
            validation_table,
        ),
        "svm_vs_pitch.nc": (
            "## SVM against the pitch\n\nThe SVM trained at the nominal pitch against the"
            " labels with the gates re-placed (`svm_vs_pitch.nc`).\n\n",
            svm_pitch_table,
        ),
        "poisson_convergence.nc": (
            "## Poisson convergence\n\nt against the Poisson grid's spacings, relative to"
            " t extrapolated to h, dz -> 0 (`poisson_convergence.nc`).\n\n",
            poisson_convergence_table,
        ),
    }
    for filename, (intro, table) in netcdf.items():
        found = per_design(results_dir, filename, names)
        if found:
            sections.append(intro + table({d: io.load(p) for d, p in found.items()}))
    times = job_times(benchmarks_dir, names)
    if times:
        sections.append(
            "## Job times\n\nWall time of the run's jobs from Snakemake's benchmark files"
            " (summed over jobs; the jobs that made a file earlier and were not rerun count"
            " with their last run).\n\n" + job_times_table(times)
        )
    return "\n".join(sections)
