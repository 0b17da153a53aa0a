"""Configuration: validation against ``config/schema.yaml`` with defaults filled in.

Errors name the offending key as a dotted path and say how to fix it, before any job runs::

    config error at 'designs.model.pitch_nm': 'abc' is not of type 'number'
      (Nominal dot pitch a_nom (nm); ...). Fix the value in your config file.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
from jsonschema import Draft202012Validator

from qdlib.io import read_yaml

PROJECT_ROOT = Path(__file__).resolve().parent.parent
SCHEMA_PATH = PROJECT_ROOT / "config" / "schema.yaml"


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


_DefaultsValidator = _with_defaults(Draft202012Validator)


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
        return f"config error at '{where}': {msg}. Remove or rename the key (typo?)."
    hint = error.schema.get("description", "") if isinstance(error.schema, dict) else ""
    hint = f" ({' '.join(hint.split())})" if hint else ""
    return f"config error at '{where}': {msg}{hint}. Fix the value in your config file."


def _deepest(error: jsonschema.ValidationError) -> jsonschema.ValidationError:
    # if/then branches wrap the real failure; report the most specific one.
    while error.context:
        error = max(error.context, key=lambda e: len(e.absolute_path))
    return error


def validate(config: dict, schema: dict | None = None) -> dict:
    """Validate ``config`` (in place) and fill in the schema defaults.

    Returns
    -------
    dict
        The same dict, completed with defaults.

    Raises
    ------
    ConfigError
        Naming every offending key with a dotted path.
    """
    schema = load_schema() if schema is None else schema
    if not isinstance(config, dict):
        raise ConfigError(
            f"config must be a mapping of keys to values, got {type(config).__name__}"
        )
    validator = _DefaultsValidator(schema)
    errors = sorted(validator.iter_errors(config), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        messages = sorted({_describe(_deepest(e)) for e in errors})
        raise ConfigError("\n".join(messages))
    return config


def load(path: str | Path) -> dict:
    """Read and validate one config file."""
    config = read_yaml(path) or {}
    try:
        return validate(config)
    except ConfigError as err:
        raise ConfigError(f"{path}:\n{err}") from None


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
