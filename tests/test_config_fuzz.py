"""Config fuzzer: random mutations of ``config/config.yaml`` through the validation.

A mutant either passes or raises one :class:`ConfigError` whose every error names a key path;
any other exception (a traceback a user would see) fails. A few passing mutants then go
through ``snakemake -n``, which must plan them without error. Hypothesis runs derandomised,
so CI sees the same mutants every time.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_config_checks import run_snakemake

from qdlib.config import PROJECT_ROOT, ConfigError, validate
from qdlib.io import read_yaml

BASE = read_yaml(PROJECT_ROOT / "config" / "config.yaml")
GATE_NAMES = ("X9", "B0", "P1", "B7", "A0")
ODD_VALUES = ("abc", "2nm", "1e-6", None, True, [], {}, -1, 0, 1.5, 10**9, [1], {"a": 1})


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and list indices) into ``node``, parents before children."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for key, value in node.items():
            out += _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += _paths(value, (*prefix, i))
    return out


PATHS = _paths(BASE)


def _parent(config: dict, path: tuple) -> Any:
    node = config
    for key in path[:-1]:
        node = node[key]
    return node


def _mutate(config: dict, path: tuple, kind: str, data: st.DataObject) -> None:
    """Apply one mutation of ``kind`` at ``path`` (a no-op where it does not apply)."""
    parent, last = _parent(config, path), path[-1]
    value = parent[last]
    if kind == "remove":
        del parent[last]
    elif kind == "type":
        parent[last] = data.draw(st.sampled_from(ODD_VALUES))
    elif kind == "sign" and isinstance(value, int | float) and not isinstance(value, bool):
        parent[last] = -value
    elif kind == "swap" and isinstance(value, list) and len(value) >= 2:
        parent[last] = value[::-1]
    elif kind == "gate" and isinstance(value, str):
        parent[last] = data.draw(st.sampled_from(GATE_NAMES))
    elif kind == "gate" and isinstance(value, dict) and value:
        key = data.draw(st.sampled_from(sorted(value)))
        value[data.draw(st.sampled_from(GATE_NAMES))] = value.pop(key)
    elif kind == "scale" and isinstance(value, int | float) and not isinstance(value, bool):
        parent[last] = value * data.draw(st.sampled_from([0, 0.5, 3, 1000]))


@st.composite
def mutants(draw: st.DrawFn) -> dict:
    """``config/config.yaml`` with one to three random mutations."""
    config = copy.deepcopy(BASE)
    data = draw(st.data())
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(config)
        path = draw(st.sampled_from(paths))
        kind = draw(st.sampled_from(["remove", "type", "sign", "swap", "gate", "scale"]))
        _mutate(config, path, kind, data)
    return config


def outcome(config: dict) -> str | None:
    """``None`` if ``config`` validates, else the error text (asserted to name keys)."""
    try:
        validate(copy.deepcopy(config))
    except ConfigError as err:
        message = str(err)
        for line in message.splitlines():
            assert re.match(r"config error at '[^']+': .+; fix: ", line), message
        return message
    return None


@settings(
    max_examples=200,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutants())
def test_mutants_pass_or_name_a_key(config):
    outcome(config)


# Passing mutants of the kinds above, found by the fuzzer; snakemake -n must plan them.
PLANNED = {
    "no chains": lambda c: c.pop("chains"),
    "no tables": lambda c: c["designs"]["model"].pop("tables"),
    "no fixed voltages": lambda c: c["designs"]["experimental"].pop("fixed_voltages_V"),
    "wider bounds": lambda c: c["trainset"].update(bounds_V=[-3.0, 3.0]),
}


@pytest.mark.workflow
@pytest.mark.parametrize("edit", PLANNED.values(), ids=list(PLANNED))
def test_passing_mutants_plan_in_snakemake(edit, tmp_path: Path):
    config = copy.deepcopy(BASE)
    edit(config)
    assert outcome(config) is None
    run = run_snakemake(config, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert not (tmp_path / "results").exists()
