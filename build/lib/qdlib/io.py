"""All file I/O of qdlib: NetCDF datasets, YAML files and gate-layout images.

Physics modules never touch files; rule scripts and the CLI call these functions.

NetCDF contract: every data variable and coordinate carries ``units`` and ``long_name``
attributes (checked on save), provenance is a JSON string attribute, and writes are atomic
(a temporary file in the same folder, then ``os.replace``), so an interrupted job never
leaves a half-written cache behind. Modules declare the variables of their datasets once, as
a table of :class:`Variable`, and fill it with :func:`build_dataset`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
import yaml
from numpy.typing import ArrayLike

from qdlib import __version__

ENGINE = "netcdf4"
REQUIRED_ATTRS = ("units", "long_name")


class DatasetContractError(ValueError):
    """A dataset lacks the attributes every qdlib NetCDF file must carry."""


@dataclass(frozen=True)
class Variable:
    """One entry of a Dataset table: dimension names, units and a long name."""

    dims: tuple[str, ...]
    units: str
    long_name: str


def build_dataset(
    table: Mapping[str, Variable],
    data: Mapping[str, ArrayLike],
    *,
    attrs: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """A Dataset of the entries of ``table`` that ``data`` gives values for.

    An entry named like its only dimension (``dims == (name,)``) becomes a coordinate, every
    other one a data variable; each carries ``units`` and ``long_name`` from its entry.
    Entries without a value are left out (optional variables). The variables keep the order
    of ``table``, which is their order in a NetCDF file. Values go to xarray as they are:
    arrays, lists, string lists, scalars for ``dims == ()``.

    Raises
    ------
    KeyError
        If ``data`` has a key that is not in ``table``.
    ValueError
        If a value's number of dimensions differs from its entry's ``dims``.
    """
    unknown = [name for name in data if name not in table]
    if unknown:
        raise KeyError(f"{unknown} not in the dataset table, which has {list(table)}")
    variables = {}
    for name, var in table.items():
        if name not in data:
            continue
        value = data[name]
        if np.ndim(value) != len(var.dims):
            raise ValueError(
                f"variable {name!r} has dims {var.dims} but a {np.ndim(value)}-dimensional value"
            )
        variables[name] = (var.dims, value, {"units": var.units, "long_name": var.long_name})
    # xarray makes an entry named like its only dimension an (index) coordinate; one mapping,
    # rather than separate data_vars and coords, keeps the order of the table.
    return xr.Dataset(variables, attrs=dict(attrs or {}))


@contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    Parent folders are created. The file gets the permissions a plain ``open`` would give
    (``0o666`` less the umask; ``mkstemp`` alone makes it private). On any error, including
    an interrupt, the temporary file is removed and an existing ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def missing_attributes(ds: xr.Dataset) -> list[str]:
    """Names of variables or coordinates of ``ds`` lacking ``units`` or ``long_name``."""
    bad = []
    for name, var in {**ds.coords, **ds.data_vars}.items():
        if any(key not in var.attrs for key in REQUIRED_ATTRS):
            bad.append(str(name))
    return sorted(bad)


def provenance(**items: Any) -> str:
    """JSON provenance string: the qdlib version plus the given items (config slices, seeds)."""
    return json.dumps({"qdlib_version": __version__, **items}, sort_keys=True, default=_jsonable)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot store {type(obj).__name__} in provenance")


def save(ds: xr.Dataset, path: str | os.PathLike, *, provenance_json: str | None = None) -> Path:
    """Write ``ds`` to NetCDF atomically.

    Parameters
    ----------
    ds
        Dataset whose every variable and coordinate has ``units`` and ``long_name``.
    path
        Destination; parent folders are created.
    provenance_json
        Stored as the global attribute ``provenance`` (see :func:`provenance`). When omitted
        the dataset's own ``provenance`` attribute, if any, is kept.

    Raises
    ------
    DatasetContractError
        If a variable or coordinate lacks ``units`` or ``long_name``.
    """
    bad = missing_attributes(ds)
    if bad:
        raise DatasetContractError(
            f"cannot save {path}: variables/coordinates without 'units' and 'long_name': {bad}"
        )
    path = Path(path)
    out = ds.copy()
    if provenance_json is not None:
        out.attrs["provenance"] = provenance_json
    out.attrs.setdefault("qdlib_version", __version__)
    with atomic_write(path) as tmp:
        out.to_netcdf(tmp, engine=ENGINE)
    return path


class CorruptFileError(OSError):
    """A NetCDF file that exists but cannot be read: the message names the file to delete."""


def load(path: str | os.PathLike) -> xr.Dataset:
    """Read a NetCDF file written by :func:`save` fully into memory (the file is closed).

    Raises
    ------
    FileNotFoundError
        No such file.
    CorruptFileError
        The file is not a readable NetCDF file (overwritten, cut short).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such dataset: {path}")
    with _readable(path):
        return xr.load_dataset(path, engine=ENGINE)


def read_attrs(path: str | os.PathLike) -> dict[str, Any]:
    """The global attributes of a NetCDF file, without loading its data (errors as
    :func:`load`'s)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such dataset: {path}")
    with _readable(path), xr.open_dataset(path, engine=ENGINE) as ds:
        return dict(ds.attrs)


@contextmanager
def _readable(path: Path) -> Iterator[None]:
    """Turn the NetCDF library's error on an unreadable file into a :class:`CorruptFileError`
    that says what to do: delete the file and rerun, which remakes it."""
    try:
        yield
    except OSError as err:
        if isinstance(err, FileNotFoundError | PermissionError):
            raise
        raise CorruptFileError(
            f"{path} cannot be read ({err.strerror or err}): it is corrupt or not a NetCDF "
            f"file; fix: delete it (rm '{path}') and rerun the workflow's command, which "
            "remakes it"
        ) from err


def jsonable(obj: Any) -> Any:
    """``obj`` with NumPy values as plain JSON types and NaN or inf as None (portable JSON)."""
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic | np.ndarray):
        return jsonable(_jsonable(obj))
    return obj


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (hex), read in blocks: constant memory for any size."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    except FileNotFoundError as err:
        raise FileNotFoundError(f"no such file to digest: {path}") from err


def json_digest(obj: Any) -> str:
    """SHA-256 (hex) of ``obj`` as canonical JSON (:func:`jsonable`, sorted keys)."""
    text = json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def differences(old: Any, new: Any, *, _prefix: str = "") -> dict[str, tuple[Any, Any]]:
    """``{dotted key: (old value, new value)}`` where two JSON-like values differ.

    Mappings present on both sides are compared key by key (``"inputs.files.unit"``); any
    other value, or a key missing on one side (``None`` there), is compared whole.
    """
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        out: dict[str, tuple[Any, Any]] = {}
        for key in sorted(set(old) | set(new), key=str):
            out.update(differences(old.get(key), new.get(key), _prefix=f"{_prefix}{key}."))
        return out
    return {} if old == new else {_prefix.rstrip("."): (old, new)}


def describe_differences(diff: Mapping[str, tuple[Any, Any]], *, width: int = 32) -> str:
    """One line: ``key: old -> new, ...``, each value cut to ``width`` characters."""

    def cut(value: Any) -> str:
        text = json.dumps(jsonable(value), sort_keys=True, default=str)
        return text if len(text) <= width else text[: width - 3] + "..."

    return ", ".join(f"{key}: {cut(a)} -> {cut(b)}" for key, (a, b) in diff.items())


def save_json(obj: Any, path: str | os.PathLike) -> Path:
    """Write ``obj`` as indented JSON atomically; NaN and inf become ``null`` (valid JSON)."""
    text = json.dumps(jsonable(obj), indent=2, sort_keys=True, allow_nan=False)
    with atomic_write(path) as tmp:
        tmp.write_text(text + "\n")
    return Path(path)


def read_yaml(path: str | os.PathLike) -> Any:
    """Parse a non-empty YAML file, with the file named in any error.

    Stricter than ``yaml.safe_load`` where it silently misreads a config: a repeated key is an
    error (not "the last one wins"), and ``1e-6`` is a float, as in YAML 1.2 (YAML 1.1 needs
    ``1.0e-6`` and reads ``1e-6`` as a string).
    """

    # Defined here so that io.py's change stays inside this one function.
    class Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
            seen: set = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if key_node.tag != "tag:yaml.org,2002:merge" and key in seen:
                    raise yaml.constructor.ConstructorError(
                        "while reading a mapping", node.start_mark,
                        f"found the key {key!r} twice", key_node.start_mark,
                    )
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    path = Path(path)
    try:
        with path.open() as fh:
            data = yaml.load(fh, Loader=Loader)
    except OSError as err:
        raise FileNotFoundError(f"cannot read YAML file {path}: {err.strerror}") from err
    except (yaml.YAMLError, TypeError) as err:  # TypeError: an unhashable key
        raise ValueError(f"{path} is not valid YAML: {err}") from err
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a text file (YAML is UTF-8 text)") from None
    if data is None:
        raise ValueError(f"{path} is empty: it needs at least one 'key: value' line")
    return data


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read a gate-layout image as an ``(rows, cols, 3)`` uint8 RGB array.

    Greyscale and palette images are converted to RGB; an alpha channel is dropped after
    checking that the image is fully opaque (transparent pixels have no defined colour).
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as img:
            img.load()
            if img.mode in ("RGBA", "LA", "PA") or "transparency" in img.info:
                rgba = np.asarray(img.convert("RGBA"))
                if (rgba[..., 3] < 255).any():
                    raise ValueError(
                        f"gate image {path} has transparent pixels; flatten it onto the "
                        "background colour first"
                    )
            rgb = np.asarray(img.convert("RGB"))
    except FileNotFoundError as err:
        raise FileNotFoundError(f"gate image not found: {path}") from err
    except (UnidentifiedImageError, OSError) as err:
        raise ValueError(f"cannot read gate image {path}: not a readable image ({err})") from err
    return np.ascontiguousarray(rgb, dtype=np.uint8)
