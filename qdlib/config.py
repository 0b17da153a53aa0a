"""Configuration: validation against ``config/schema.yaml`` with defaults filled in, then the
semantic checks of :mod:`qdlib.config_checks` (rules across keys, gate names and files).

Errors name the offending key as a dotted path and say how to fix it, before any job runs::

    config error at 'designs.model.pitch_nm': 'abc' is not of type 'number'
      (Nominal dot pitch a_nom (nm); ...); fix: give a number
    config error at 'designs.model.window_gates': no gate named ['X9'] in this design; gates
      are ['B0', 'P0', 'B1', 'P1', 'B2']; fix: list five gates of the design, ...

Image legends have their own schema, ``config/legend_schema.yaml``, and GDSII legends
theirs, ``config/gds_legend_schema.yaml`` (:func:`validate_legend`).

A user config is read as "the default run, changed here" (:func:`overlay`): it is laid over
``config/config.yaml``, nested settings merging key by key, while the named maps
:data:`REPLACED_MAPS` (``designs``, ``bo.studies``, ``chains``) that a user config gives replace
the default ones whole.

Only the default run writes ``results/``: a config that changes anything but ``run`` and names
no ``run.name`` is given one (:func:`derived_run_name`), so that it can never overwrite the
default run's files.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import jsonschema
from jsonschema import Draft202012Validator

from qdlib.io import read_yaml

PROJECT_ROOT = Path(__file__).resolve().parent.parent
SCHEMA_PATH = PROJECT_ROOT / "config" / "schema.yaml"
DEFAULT_CONFIG_PATH = PROJECT_ROOT / "config" / "config.yaml"
# Maps of named items: a user config that gives one means exactly these items.
REPLACED_MAPS: tuple[tuple[str, ...], ...] = (("designs",), ("bo", "studies"), ("chains",))
LEGEND_SCHEMA_PATH = PROJECT_ROOT / "config" / "legend_schema.yaml"
GDS_LEGEND_SCHEMA_PATH = PROJECT_ROOT / "config" / "gds_legend_schema.yaml"


class ConfigError(ValueError):
    """The configuration does not match the schema."""


def _with_defaults(validator_class: type) -> type:
    """Validator that also writes each property's ``default`` into the instance.

    Defaults are deep-copied so that filled-in configs never share objects with the schema.
    """
    validate_properties = validator_class.VALIDATORS["properties"]

    def set_defaults(validator: Any, properties: dict, instance: Any, schema: dict) -> Iterator:
        if isinstance(instance, dict):
            for name, sub in properties.items():
                if isinstance(sub, dict) and "default" in sub and name not in instance:
                    instance[name] = copy.deepcopy(sub["default"])
        yield from validate_properties(validator, properties, instance, schema)

    return jsonschema.validators.extend(validator_class, {"properties": set_defaults})


def _strict_integers(validator_class: type) -> type:
    """Validator whose ``integer`` is an int: JSON Schema counts 1500.0 (``1.5e3``) as one,
    which then reaches code that needs a count."""
    checker = validator_class.TYPE_CHECKER.redefine(
        "integer", lambda _, value: isinstance(value, int) and not isinstance(value, bool)
    )
    return jsonschema.validators.extend(validator_class, type_checker=checker)


_DefaultsValidator = _with_defaults(_strict_integers(Draft202012Validator))


def load_schema(path: str | Path = SCHEMA_PATH) -> dict:
    return read_yaml(path)


def _dotted(path: Any) -> str:
    return ".".join(str(p) for p in path) or "<top level>"


def _describe(error: jsonschema.ValidationError) -> str:
    where = _dotted(error.absolute_path)
    msg = error.message
    if error.validator == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        msg += f"; allowed keys here: {allowed}" if allowed else ""
        return f"config error at '{where}': {msg}; fix: remove or rename the key (typo?)"
    hint = error.schema.get("description", "") if isinstance(error.schema, dict) else ""
    hint = f" ({_first_sentence(hint)})" if hint else ""
    return f"config error at '{where}': {msg}{hint}; fix: {_fix(error)}"


def _first_sentence(text: str, limit: int = 160) -> str:
    """A key's description in an error: its first sentence, at most ``limit`` characters."""
    text = " ".join(text.split())
    end = text.find(". ")
    text = text if end < 0 else text[: end + 1]
    return text if len(text) <= limit else text[: limit - 3].rstrip() + "..."


def _fix(error: jsonschema.ValidationError) -> str:
    """What to write instead, with a hint for numbers that were read as strings and for
    whole numbers written with a decimal point or an exponent."""
    expected = error.validator_value if error.validator == "type" else None
    if (isinstance(error.instance, float) and expected is not None
            and "integer" in ([expected] if isinstance(expected, str) else expected)):
        whole = int(error.instance) if error.instance.is_integer() else None
        example = f" ({whole}, not {error.instance!r})" if whole is not None else ""
        return f"write a whole number without a decimal point or exponent{example}"
    if error.validator == "type" and isinstance(error.instance, str):
        try:
            float(error.instance)
        except ValueError:
            return "give a plain value of that type (units belong in the key name, not the value)"
        return (
            "write it as a number: no quotes, and a decimal point before any exponent "
            "(1.0e-6; YAML 1.1 readers take 1e-6 for a string)"
        )
    return "change the value in your config file"


def _deepest(error: jsonschema.ValidationError) -> jsonschema.ValidationError:
    # if/then branches wrap the real failure; report the most specific one.
    while error.context:
        error = max(error.context, key=lambda e: len(e.absolute_path))
    return error


def _schema_errors(instance: Any, validator: Any) -> list[str]:
    errors = validator.iter_errors(instance)
    return sorted({_describe(_deepest(e)) for e in errors})


def validate(config: dict, schema: dict | None = None) -> dict:
    """Validate ``config`` (in place), fill in the schema defaults, then check its semantics.

    The semantic checks (:func:`qdlib.config_checks.check`) run once the schema passes: they
    rely on its types and defaults.

    Returns
    -------
    dict
        The same dict, completed with defaults.

    Raises
    ------
    ConfigError
        Naming every offending key with a dotted path, and the fix.
    """
    if not isinstance(config, dict):
        raise ConfigError(
            f"config error at '<top level>': the config must be a mapping of keys to values, "
            f"got {type(config).__name__}; fix: write 'key: value' lines"
        )
    schema = load_schema() if schema is None else schema
    messages = _schema_errors(config, _DefaultsValidator(schema))
    if not messages:
        # Imported here: config_checks builds designs, whose image lookup uses this module.
        from qdlib.config_checks import check
        from qdlib.run_checks import check_run

        messages = [str(issue) for issue in [*check(config), *check_run(config)]]
    if messages:
        raise ConfigError("\n".join(messages))
    return config


def validate_legend(
    legend: Any, *, source: str | Path = "legend", schema_path: Path = LEGEND_SCHEMA_PATH
) -> dict:
    """Check a parsed legend against its schema: ``config/legend_schema.yaml`` (an image's,
    the default) or :data:`GDS_LEGEND_SCHEMA_PATH` (a GDSII layout's).

    Raises
    ------
    ConfigError
        Naming ``source`` and every offending key of the legend.
    """
    messages = _schema_errors(legend, Draft202012Validator(load_schema(schema_path)))
    if messages:
        raise ConfigError(
            f"legend {source}: " + "; ".join(m.removeprefix("config error ") for m in messages)
        )
    return legend


def overlay(base: dict, user: dict, _at: tuple[str, ...] = ()) -> dict:
    """``user`` laid over ``base`` (neither is modified).

    Mappings merge key by key, recursively, except at the paths of :data:`REPLACED_MAPS`,
    where the user's map replaces the base's whole; any other user value (lists included)
    replaces the base's.
    """
    merged = copy.deepcopy(base)
    for key, value in user.items():
        at = (*_at, str(key))
        old = merged.get(key)
        if isinstance(value, dict) and isinstance(old, dict) and at not in REPLACED_MAPS:
            merged[key] = overlay(old, value, at)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def read(path: str | Path) -> dict:
    """Read one config file with qdlib's YAML reader (an empty file or a repeated key is an
    error); not validated."""
    try:
        config = read_yaml(path)
    except ValueError as err:
        raise ConfigError(
            f"config error in {err}; fix: write the config as 'key: value' lines, each key once"
        ) from None
    if not isinstance(config, dict):
        raise ConfigError(
            f"config error in {path}: the config must be a mapping of keys to values, got "
            f"{type(config).__name__}; fix: write 'key: value' lines"
        )
    return config


def effective(user: dict, *, sources: Sequence[str | Path] = ()) -> dict:
    """The validated config of a run: ``user`` over the default config (:func:`overlay`),
    with its run's name (:func:`derived_run_name` of ``user`` read from the files ``sources``
    when it names none)."""
    default = read(DEFAULT_CONFIG_PATH)
    merged = overlay(default, user)
    run = merged.get("run", {})
    if isinstance(run, dict) and not run.get("name"):  # else the schema reports it
        if name := derived_run_name(merged, default, sources):
            merged["run"] = {**run, "name": name}
    return validate(merged)


def derived_run_name(merged: dict, default: dict, sources: Sequence[str | Path] = ()) -> str:
    """The name of a run whose config names none: ``""`` (the default run, writing
    ``results/``) when ``merged`` is the ``default`` config once the schema's defaults are
    filled in (``run`` and :data:`EXECUTION_KEYS` aside: ``run.baselines`` adds studies to the
    default run, and those keys change how it runs, not what it computes); else the stem of
    :func:`naming_source` (its characters outside ``[A-Za-z0-9_-]`` as ``-``, and ``-run``
    added if the default run has a folder of that name, :func:`default_run_folders`); else
    ``custom-`` and 8 hex digits of the settings (a config given by ``--config`` values
    alone)."""
    if _what_it_computes(_filled(merged)) == _what_it_computes(_filled(default)):
        return ""
    source = naming_source(sources)
    if source is not None:
        stem = _name_of(source)
        taken = {name.lower() for name in default_run_folders(default)}
        return f"{stem}-run" if stem.lower() in taken else stem
    text = json.dumps(_what_it_computes(merged), sort_keys=True, default=str)
    return f"custom-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


def naming_source(sources: Sequence[str | Path]) -> Path | None:
    """The config file a run without ``run.name`` is named after: the first of ``sources``
    that is not the default config, sets more than ``run`` and has a usable stem (None:
    none)."""
    for source in sources:
        path = Path(source)
        if path.resolve() == DEFAULT_CONFIG_PATH.resolve():
            continue
        try:
            keys = set(read(path))
        except ConfigError:
            continue  # reported when it is read for the run
        if keys - {"run"} and _name_of(path):
            return path
    return None


def _name_of(path: Path) -> str:
    """A run name from a file's stem: characters outside ``[A-Za-z0-9_-]`` as ``-``, none
    leading with ``-`` or ``_`` (empty: none usable)."""
    return re.sub(r"[^A-Za-z0-9_-]", "-", path.stem).lstrip("-_")


EXECUTION_KEYS: tuple[tuple[str, str], ...] = (
    ("bo", "storage"), ("bo", "heartbeat_s"), ("poisson", "workers"),
)
"""Settings that change how a run executes (where its studies live, threads), not its
results: a config that changes only these is still the default run."""


def _what_it_computes(config: dict) -> dict:
    out = {key: value for key, value in config.items() if key != "run"}
    for block, key in EXECUTION_KEYS:
        if isinstance(out.get(block), dict):
            out[block] = {k: v for k, v in out[block].items() if k != key}
    return out


RESERVED_FOLDERS: tuple[str, ...] = ("figures",)
"""Folders of ``results/`` (or ``results/{run.name}/``) that no design, chain or run may take."""


def default_run_folders(default: dict) -> set[str]:
    """The folders the ``default`` config's run writes in ``results/``: its designs' (those
    derived for its tables included) and chains', and :data:`RESERVED_FOLDERS`; a named run
    (``results/{run.name}/``) must not take one."""
    from qdlib.layouts.design import all_designs

    try:
        designs = set(all_designs(_filled(default)))
    except (ValueError, KeyError, TypeError):  # a broken default config: its named designs
        designs = set(default.get("designs", {}))
    return {*designs, *default.get("chains", {}), *RESERVED_FOLDERS}


def _filled(config: dict) -> dict:
    """A copy of ``config`` with the schema's defaults filled in (errors are left for
    :func:`validate` to report)."""
    filled = copy.deepcopy(config)
    for _ in _DefaultsValidator(load_schema()).iter_errors(filled):
        pass
    return filled


def load(*paths: str | Path) -> dict:
    """Read config files (later ones over earlier ones), lay them over the default config and
    validate the result; no path gives the default run."""
    user: dict = {}
    for path in paths:
        user = overlay(user, read(path))
    try:
        return effective(user, sources=paths)
    except ConfigError as err:
        where = ", ".join(str(p) for p in paths) or str(DEFAULT_CONFIG_PATH)
        raise ConfigError(f"{where}:\n{err}") from None


def run_dir(config: dict, root: str = "results") -> str:
    """``{root}/`` or ``{root}/{run.name}/``, with the trailing slash (a path prefix): where a
    run writes its results, logs and benchmark records."""
    name = config["run"]["name"]
    return f"{root}/{name}/" if name else f"{root}/"


def design_hubbard(config: dict, design: str) -> dict:
    """The ``hubbard`` block a design is evaluated with: the run's, with an array design's own
    ``hubbard`` keys (its basis) laid over it."""
    return {**config["hubbard"], **(config["designs"][design].get("hubbard") or {})}


def run_studies(config: dict) -> dict:
    """The studies a run makes, by name: every configured study, except those marked
    ``baseline`` unless ``run.baselines`` is on."""
    studies = config["bo"]["studies"]
    if config["run"]["baselines"]:
        return dict(studies)
    return {name: study for name, study in studies.items() if not study["baseline"]}


def resolve_path(path: str | Path, *, workdir: str | Path = ".") -> Path:
    """Find a config-relative file: absolute, else in ``workdir``, else in the project root."""
    path = Path(path)
    if path.is_absolute():
        candidates = [path]
    else:
        candidates = [Path(workdir) / path, PROJECT_ROOT / path]
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    raise FileNotFoundError(
        f"file {str(path)!r} named in the config was not found (looked in "
        f"{', '.join(str(c.parent) for c in candidates)})"
    )
