"""NetCDF contract: atomic writes, units and long_name everywhere, provenance."""

import json

import numpy as np
import pytest
import xarray as xr

from qdlib import io


def _ds() -> xr.Dataset:
    return xr.Dataset(
        {"V": (("x",), np.arange(3.0), {"units": "meV", "long_name": "potential"})},
        coords={"x": ("x", [0.0, 5.0, 10.0], {"units": "nm", "long_name": "position"})},
    )


def test_round_trip_with_provenance(tmp_path):
    path = io.save(_ds(), tmp_path / "sub" / "a.nc", provenance_json=io.provenance(seed=3))
    back = io.load(path)
    xr.testing.assert_identical(back["V"], _ds()["V"])
    meta = json.loads(back.attrs["provenance"])
    assert meta["seed"] == 3 and "qdlib_version" in meta
    assert list(path.parent.iterdir()) == [path]  # no temporary file left behind


def test_missing_attributes_are_refused(tmp_path):
    ds = _ds()
    ds["W"] = ("x", np.ones(3))
    with pytest.raises(io.DatasetContractError, match=r"\['W'\]"):
        io.save(ds, tmp_path / "a.nc")
    assert not any(tmp_path.iterdir())


def test_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    path = io.save(_ds(), tmp_path / "a.nc")
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise KeyboardInterrupt  # an interrupted job

    monkeypatch.setattr(xr.Dataset, "to_netcdf", boom)
    with pytest.raises(KeyboardInterrupt):
        io.save(_ds() * 2, path)
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


def test_load_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such dataset"):
        io.load(tmp_path / "nope.nc")


def test_read_yaml_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        io.read_yaml(bad)
    with pytest.raises(FileNotFoundError):
        io.read_yaml(tmp_path / "missing.yaml")


def test_written_files_are_not_private(tmp_path):
    import os

    umask = os.umask(0o022)
    try:
        path = io.save(_ds(), tmp_path / "a.nc")
        json_path = io.save_json({"x": float("nan")}, tmp_path / "a.json")
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o644
    assert json_path.read_text().strip() == '{\n  "x": null\n}'


# ----------------------------------------------------------------------------- build_dataset

TABLE = {
    "x": io.Variable(("x",), "nm", "position"),
    "name": io.Variable(("x",), "1", "point name"),
    "V": io.Variable(("x",), "meV", "potential"),
    "M": io.Variable(("x", "y"), "1", "matrix"),
    "E0": io.Variable((), "meV", "offset"),
    "W": io.Variable(("x",), "meV", "optional potential"),
}


def _built() -> xr.Dataset:
    return io.build_dataset(
        TABLE,
        {
            "x": [0.0, 5.0, 10.0],
            "name": np.array(["a", "b", "c"]),
            "V": np.arange(3.0),
            "M": np.ones((3, 2)),
            "E0": 1.5,
        },
        attrs={"seed": 3},
    )


def test_build_dataset_coordinates_and_variables():
    ds = _built()
    assert list(ds.coords) == ["x"]
    assert list(ds.data_vars) == ["name", "V", "M", "E0"]
    assert list(ds.variables) == ["x", "name", "V", "M", "E0"]  # the table's order
    assert ds["M"].dims == ("x", "y") and ds["E0"].dims == ()
    assert ds["name"].values.tolist() == ["a", "b", "c"]
    assert ds.attrs == {"seed": 3}
    assert io.missing_attributes(ds) == []
    assert ds["V"].attrs == {"units": "meV", "long_name": "potential"}
    assert ds["x"].attrs == {"units": "nm", "long_name": "position"}


def test_build_dataset_leaves_out_optional_entries():
    ds = _built()
    assert "W" not in ds.variables
    assert "W" in io.build_dataset(TABLE, {"x": [0.0], "W": [1.0]}).data_vars


def test_build_dataset_refuses_unknown_keys():
    with pytest.raises(KeyError, match=r"\['U'\].*'x'.*'W'"):
        io.build_dataset(TABLE, {"x": [0.0], "U": [1.0]})


def test_build_dataset_refuses_wrong_ndim():
    with pytest.raises(ValueError, match="'M'"):
        io.build_dataset(TABLE, {"M": np.ones(3)})
    with pytest.raises(ValueError, match="'E0'"):
        io.build_dataset(TABLE, {"E0": [1.0]})


def test_build_dataset_round_trip(tmp_path):
    ds = _built()
    back = io.load(io.save(ds, tmp_path / "t.nc"))
    xr.testing.assert_identical(back.drop_attrs(deep=False), ds.drop_attrs(deep=False))
    assert back.attrs["seed"] == 3


@pytest.mark.parametrize("content", [b"not a netCDF file\n", b"\x89HDF\r\n\x1a\n" + b"\0" * 64])
def test_an_unreadable_dataset_names_the_file_to_delete(tmp_path, content):
    path = tmp_path / "shard_0.nc"
    path.write_bytes(content)
    for read in (io.load, io.read_attrs):
        with pytest.raises(io.CorruptFileError, match=rf"{path} cannot be read .*fix: delete "
                                                     rf"it \(rm '{path}'\) and rerun"):
            read(path)
