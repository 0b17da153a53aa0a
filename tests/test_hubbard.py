"""Hubbard parameters e, t, U, J, lever arms and tables.

Most tests use synthetic unit potentials of a model chain (Gaussian plunger bumps, barrier
ridges along y; ``phi`` in V/V, electrons): with ``P = 0.1 V`` the wells are ~30 meV deep,
``hbar w ~ 7.5 meV``, ``t ~ -0.13 meV`` at pitch 70 nm and ``B1 = 0``, on h = 4 nm.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from numpy.testing import assert_allclose

from qdlib.electrostatics.pitch import PitchStack
from qdlib.electrostatics.poisson import PoissonProblem
from qdlib.electrostatics.unit_potentials import unit_potentials
from qdlib.hubbard.exchange import exchange_meV
from qdlib.hubbard.levels import lever_arms
from qdlib.hubbard.model import hubbard_parameters
from qdlib.layouts.gates import LateralGrid
from qdlib.layouts.heterostructure import Heterostructure
from qdlib.layouts.shapes import model_design, model_gate_names
from qdlib.material import Material
from qdlib.states.lcho import WellError
from qdlib.states.sites import HubbardSettings
from qdlib.states.window import potential_at_pitch
from qdlib.tables.sweeps import table_vs_barrier, table_vs_pitch
from qdlib.tables.validation import pitch_validation

FOURIER = HubbardSettings(coulomb="fourier")
MAT = Material()
H = 4.0  # nm
PITCH = 70.0  # nm
CENTRES = np.array([[-PITCH / 2, 0.0], [PITCH / 2, 0.0]])
Z0 = {"B0": -0.05, "P0": 0.1, "B1": 0.0, "P1": 0.1, "B2": -0.05}


def unit_chain(pitch: float, n_dots: int = 2, half_x_nm: float | None = None) -> xr.Dataset:
    """Synthetic unit potentials of the model chain ``B0 P0 ... B{N}`` at ``pitch``, on a
    window reaching 160 nm beyond the outer dots (or ``half_x_nm`` either side of 0)."""
    half_x = (n_dots - 1) / 2 * pitch + 160.0 if half_x_nm is None else half_x_nm
    x = np.arange(-np.floor(half_x / H) * H, half_x + H / 2, H)
    y = np.arange(-80.0, 80.0 + H / 2, H)
    X, Y = np.meshgrid(x, y)
    phi = []
    for k in range(n_dots + 1):
        phi.append(0.2 * np.exp(-((X - (k - n_dots / 2) * pitch) ** 2) / (2 * 12.0**2)))
        if k < n_dots:
            r2 = (X - (k - (n_dots - 1) / 2) * pitch) ** 2 + Y**2
            phi.append(0.3 * np.exp(-r2 / (2 * 25.0**2)))
    return xr.Dataset(
        {
            "phi": (("gate", "y", "x"), np.array(phi), {"units": "V/V"}),
            "phi0": (("y", "x"), np.zeros(X.shape), {"units": "V"}),
        },
        coords={"gate": list(model_gate_names(n_dots)), "y": y, "x": x},
    )


@pytest.fixture(scope="module")
def unit() -> xr.Dataset:
    return unit_chain(PITCH)


def window(unit: xr.Dataset, voltages: dict[str, float], pitch: float | None = None):
    return potential_at_pitch(
        unit, voltages, centres_nm=CENTRES, material=MAT, pitch_nm=pitch
    )


def assert_cf_attrs(ds: xr.Dataset) -> None:
    for name in (*ds.data_vars, *ds.coords):
        attrs = ds[name].attrs
        assert attrs.get("units") and attrs.get("long_name"), name


# --------------------------------------------------------------------------- e, t, U, J


def test_lcho_matches_grid_on_a_symmetric_double_well(unit: xr.Dataset) -> None:
    """t: 2 % at n_shell = 4 (measured -1.6 %), 0.2 % at n_shell = 6 (-0.07 %)."""
    w = window(unit, Z0)
    ref = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                             settings=HubbardSettings(method="grid", coulomb="fourier"))
    t_ref = ref.t_meV[0, 1]
    assert -0.3 < t_ref < -0.05
    assert_allclose(ref.e_meV[0], ref.e_meV[1], rtol=1e-9)
    assert_allclose(ref.t_meV, ref.t_meV.T, atol=0)
    for n_shell, rtol in ((4, 2e-2), (6, 2e-3)):
        hub = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                                 settings=HubbardSettings(n_shell=n_shell, coulomb="fourier"))
        assert_allclose(hub.t_meV[0, 1], t_ref, rtol=rtol, err_msg=f"n_shell={n_shell}")
        assert_allclose(hub.e_meV, ref.e_meV, atol=0.1 * abs(t_ref))
        assert_allclose(hub.U_meV, ref.U_meV, rtol=2e-3)
        assert np.all(hub.energies_meV >= ref.energies_meV - 1e-9)  # variational
    assert ref.method == "grid" and ref.coulomb == "fourier"
    assert ref.orbitals.shape == (2, *w.potential.shape)


def test_vegas_U_agrees_with_the_deterministic_value(unit: xr.Dataset) -> None:
    w = window(unit, Z0)
    kwargs = {"centres_nm": w.centres_nm, "material": MAT}
    exact = hubbard_parameters(w.potential, settings=FOURIER, **kwargs)
    assert np.all(exact.U_sdev_meV == 0)
    mc = hubbard_parameters(w.potential, seed=3, **kwargs)
    assert np.all(np.abs(mc.U_meV - exact.U_meV) < 3 * mc.U_sdev_meV)
    assert np.all(mc.U_sdev_meV < 1e-2 * mc.U_meV)  # the 1 % budget, default neval
    assert 5.0 < exact.U_meV[0] < 10.0  # ~7.3 meV for l ~ 15 nm in a 10 nm well
    again = hubbard_parameters(w.potential, seed=3, **kwargs)
    assert_allclose(again.U_meV, mc.U_meV, rtol=0, atol=0)
    # A thinner well packs the charge closer: U grows.
    thin = hubbard_parameters(
        w.potential, settings=HubbardSettings(coulomb="fourier", well_width_nm=2.0), **kwargs
    )
    assert np.all(thin.U_meV > exact.U_meV)


def test_exchange_is_the_detuned_two_site_result(unit: xr.Dataset) -> None:
    for voltages in (Z0, {**Z0, "P1": 0.102}):
        w = window(unit, voltages)
        hub = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                                 settings=FOURIER)
        t, (U0, U1) = hub.t_meV[0, 1], hub.U_meV
        eps = hub.e_meV[0] - hub.e_meV[1]
        # Second order in t with the detuned (2,0) and (0,2) energies U0 + eps, U1 - eps; the
        # exact value differs at fourth order, (t / U)^2 relative.
        second_order = 2 * t**2 / (U0 + eps) + 2 * t**2 / (U1 - eps)
        rel = 20 * (t / min(U0 + eps, U1 - eps)) ** 2
        assert_allclose(hub.J_meV[0, 1], second_order, rtol=rel)
        assert hub.J_meV[0, 1] < second_order  # level repulsion: exact below second order
        assert_allclose(hub.J_meV, hub.J_meV.T, atol=0)
        assert np.all(np.diag(hub.J_meV) == 0) and np.all(np.diag(hub.t_meV) == 0)


@pytest.mark.parametrize("method", ["lcho", "grid"])
def test_detuned_double_well(unit: xr.Dataset, method: str) -> None:
    """A more positive P1 deepens the right well: e_R < e_L, by about its lever arm x dZ."""
    w = window(unit, {**Z0, "P1": 0.103})
    hub = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                             settings=HubbardSettings(method=method, n_shell=6,
                                                      coulomb="fourier"))
    e_left, e_right = hub.e_meV
    assert 0.5 < e_left - e_right < 1.0  # ~ 260 meV/V x 3 mV
    h = np.diag(hub.e_meV) + hub.t_meV
    assert_allclose(np.linalg.eigvalsh(h), hub.energies_meV, atol=1e-10)
    assert np.all(hub.projection_weight > 0.9)
    x = hub.x_nm
    assert np.sum(hub.orbitals[0][:, x < 0] ** 2) * H * H > 0.9  # orbital 0 is the left dot


def test_hubbard_parameters_result_is_frozen(unit: xr.Dataset) -> None:
    w = window(unit, Z0)
    hub = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                             settings=FOURIER)
    with pytest.raises(ValueError, match="read-only"):
        hub.t_meV[0, 1] = 1.0
    with pytest.raises(AttributeError):
        hub.method = "grid"  # type: ignore[misc]
    assert_allclose(hub.centres_nm[:, 0], [-PITCH / 2, PITCH / 2], atol=5.0)


# ------------------------------------------------------------------------------ lever arms


@pytest.mark.parametrize("pitch", [None, 77.3])
def test_lever_arms_match_finite_differences(unit: xr.Dataset, pitch: float | None) -> None:
    """First order vs central differences of e: 1e-3 of the largest arm (measured 3e-4)."""
    voltages = {**Z0, "B1": -0.02, "P1": 0.1003}  # t ~ detuning: the orbitals rotate most
    arms = lever_arms(unit, voltages, centres_nm=CENTRES, material=MAT, pitch_nm=pitch)
    assert arms.dims == ("dot", "gate") and arms.attrs["units"] == "meV/V"
    gates = list(arms.gate.values)
    fd = np.empty(arms.shape)
    step = 1e-4  # V
    for k, g in enumerate(gates):
        e = []
        for sign in (1, -1):
            w = window(unit, {**voltages, g: voltages[g] + sign * step}, pitch)
            e.append(hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                                        settings=FOURIER).e_meV)
        fd[:, k] = (e[0] - e[1]) / (2 * step)
    assert_allclose(arms.values, fd, rtol=0, atol=1e-3 * np.abs(fd).max())
    # Each dot's own plunger dominates, and lowers its level.
    assert gates[int(np.argmin(arms.values[0]))] == "P0"
    assert gates[int(np.argmin(arms.values[1]))] == "P1"
    subset = lever_arms(unit, voltages, centres_nm=CENTRES, material=MAT, pitch_nm=pitch,
                        gates=["P1", "B1"])
    assert_allclose(subset.values, arms.sel(gate=["P1", "B1"]).values, rtol=1e-12)


# ------------------------------------------------------------------------------- bad input


def test_bad_input_raises(unit: xr.Dataset) -> None:
    w = window(unit, Z0)
    V, c = w.potential, w.centres_nm
    kwargs = {"material": MAT, "settings": FOURIER}
    with pytest.raises(ValueError, match="NaN") as info:
        hubbard_parameters(V.where(V.x < 60), centres_nm=c, **kwargs)
    assert not isinstance(info.value, WellError)
    with pytest.raises(WellError, match="no local minimum"):
        hubbard_parameters(V, centres_nm=[[-35.0, 0.0], [35.0, 75.0]], **kwargs)
    merged = window(unit, {**Z0, "B1": 0.1})  # an attractive middle barrier: one well
    with pytest.raises(WellError, match=r"merged|no local minimum"):
        hubbard_parameters(merged.potential, centres_nm=c, **kwargs)
    for bad, match in (
        ({"method": "exact"}, "method"),
        ({"coulomb": "fft"}, "coulomb"),
        ({"n_shell": -1}, "n_shell"),
        ({"n_shell": 2.5}, "n_shell"),
        ({"well_width_nm": -1.0}, "well_width_nm"),
        ({"coulomb": "vegas", "neval": 10}, "neval"),
    ):
        with pytest.raises(ValueError, match=match):
            HubbardSettings(**{"coulomb": "fourier", **bad})
    with pytest.raises(ValueError, match="shape"):
        hubbard_parameters(V, centres_nm=[0.0, 1.0], **kwargs)
    with pytest.raises(KeyError, match="no gate"):
        lever_arms(unit, Z0, centres_nm=CENTRES, material=MAT, gates=["P7"])
    with pytest.raises(KeyError, match="no voltage"):
        lever_arms(unit, {"P0": 0.1}, centres_nm=CENTRES, material=MAT)


# ---------------------------------------------------------------------------------- tables


def test_table_vs_pitch_contract(unit: xr.Dataset, tmp_path) -> None:
    pitches = [60.0, 70.0, 100.0]
    ds = table_vs_pitch(unit, Z0, pitches, centres_nm=CENTRES, material=MAT)
    assert dict(ds.sizes) == {"pitch": 3, "bond": 1, "dot": 2, "level": 2}
    assert ds.t.dims == ("pitch", "bond") and ds.U.dims == ("pitch", "dot")
    assert_cf_attrs(ds)
    assert ds.pitch.attrs["units"] == "nm" and ds.t.attrs["units"] == "meV"
    assert bool(ds.valid.all()) and ds.attrs["failures"] == ""
    assert bool(ds.U_screened.isnull().all())  # no electrostatics given
    t = ds.t.isel(bond=0).values
    assert np.all(np.diff(np.abs(t)) < 0)
    U_bond = 2 / (1 / ds.U.isel(dot=0) + 1 / ds.U.isel(dot=1))
    J_ed = exchange_meV(ds.e.isel(dot=0), ds.e.isel(dot=1), t, ds.U.isel(dot=0),
                        ds.U.isel(dot=1))
    assert_allclose(ds.J.isel(bond=0), J_ed, rtol=1e-12)
    assert_allclose(ds.U_over_t.isel(bond=0), U_bond / np.abs(t), rtol=1e-12)
    assert np.all(np.diff(ds.U_over_t.isel(bond=0).values) > 0)  # paper Fig. 3a
    # The nominal pitch is the nominal potential: same t as a direct call.
    w = window(unit, Z0)
    direct = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT)
    assert_allclose(ds.t.sel(pitch=70.0).values, direct.t_meV[0, 1], rtol=1e-12)
    assert_allclose(ds.U.sel(pitch=70.0).values, direct.U_meV, rtol=1e-12)
    ds.to_netcdf(tmp_path / "table.nc")  # attributes are NetCDF-serialisable
    with pytest.raises(ValueError, match="pitches_nm"):
        table_vs_pitch(unit, Z0, [70.0, -1.0], centres_nm=CENTRES, material=MAT)


def test_table_vs_pitch_screened_U_moves_each_dot_back_under_its_gate(unit: xr.Dataset) -> None:
    """Each dot has its own square gate at its nominal centre. Pitch by translation moves the
    dots, the table moves each orbital back under its gate, so the image part
    ``U_screened - U`` barely changes with the pitch; left where translation put it, the
    orbital sees another screening."""
    from qdlib.hubbard.screening import DeviceElectrostatics
    from qdlib.layouts.gates import GateDesign, LateralGrid, coverage_rectangle
    from qdlib.layouts.heterostructure import Heterostructure, Layer

    grid = LateralGrid(x_nm=unit.x.values, y_nm=unit.y.values)
    cov = np.array([coverage_rectangle(grid, (x - 10.0, x + 10.0), (-10.0, 10.0))
                    for x, _ in CENTRES])
    design = GateDesign(names=("G0", "G1"), roles=("plunger", "plunger"), coverage=cov,
                        dot_centres_nm=CENTRES, grid=grid)
    stack = Heterostructure(
        layers=(Layer("gates", 10.0, 16.0), Layer("spacer", 4.0, 16.0), Layer("well", 60.0, 16.0)),
        gate_layer="gates", two_deg_depth_nm=14.0,
    ).grid(2.0)
    device = DeviceElectrostatics(design, stack, well_width_nm=10.0)
    settings = HubbardSettings(coulomb="fourier")
    pitches = [60.0, 70.0, 100.0]
    ds = table_vs_pitch(unit, Z0, pitches, centres_nm=CENTRES, material=MAT,
                        settings=settings, electrostatics=device)
    image = (ds.U_screened - ds.U).values
    assert np.all(image < -0.05 * ds.U.values)
    w = window(unit, Z0, 100.0)
    hp = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT,
                            settings=settings)
    unmoved = device.screened_U(hp.orbitals, hp.x_nm, hp.y_nm, material=MAT).U_meV - hp.U_meV
    moved_error = np.abs(image[2] / image[1] - 1)
    unmoved_error = np.abs(unmoved / image[1] - 1)
    assert np.all(moved_error < 0.2 * unmoved_error), (moved_error, unmoved_error)
    assert np.all(np.abs(image[0] / image[1] - 1) < 0.02)


def test_table_vs_barrier_contract(unit: xr.Dataset, tmp_path) -> None:
    barrier = [-0.04, -0.02, 0.0, 0.1]  # the last merges the wells
    ds = table_vs_barrier(unit, Z0, "B1", barrier, [64.0, 76.0], centres_nm=CENTRES,
                          material=MAT)
    assert dict(ds.sizes) == {"barrier_voltage": 4, "pitch": 2, "bond": 1, "dot": 2}
    assert ds.abs_t.dims == ("barrier_voltage", "pitch", "bond")
    assert_cf_attrs(ds)
    assert ds.barrier_voltage.attrs["units"] == "V" and ds.abs_t.attrs["units"] == "meV"
    assert not ds.valid.isel(barrier_voltage=-1).any()
    assert ds.valid.isel(barrier_voltage=[0, 1, 2]).all()
    assert np.isnan(ds.abs_t.isel(barrier_voltage=-1)).all()
    assert "B1 = 0.1 V" in ds.attrs["failures"]
    abs_t = ds.abs_t.isel(barrier_voltage=[0, 1, 2], bond=0).values
    assert np.all(np.diff(abs_t, axis=0) > 0)  # a lower barrier voltage, a higher barrier
    assert np.all(np.diff(abs_t, axis=1) < 0)  # a wider pitch
    ds.to_netcdf(tmp_path / "barrier.nc")
    with pytest.raises(KeyError, match="no gate"):
        table_vs_barrier(unit, Z0, "B9", barrier, [70.0], centres_nm=CENTRES, material=MAT)


def fixed_chain(pitch: float) -> xr.Dataset:
    """:func:`unit_chain` on one window for every pitch, as a stack's solves share a grid."""
    return unit_chain(pitch, half_x_nm=220.0)


def chain_stack(pitches) -> PitchStack:
    return PitchStack.from_solves(
        pitches, [fixed_chain(a) for a in pitches],
        [[[-a / 2, 0.0], [a / 2, 0.0]] for a in pitches], nominal_pitch_nm=PITCH,
    )


def test_pitch_validation_contract() -> None:
    stack = chain_stack([60.0, 65.0, 70.0, 75.0, 80.0, 85.0])
    ds = pitch_validation(fixed_chain, Z0, [62.5, 70.0, 77.5], nominal_pitch_nm=70.0,
                          material=MAT, settings=HubbardSettings(n_shell=6), stack=stack)
    assert ds.t.dims == ("realisation", "source", "pitch", "bond")
    assert list(ds.realisation.values) == ["translation", "moved", "interpolated", "replaced"]
    assert list(ds.compared.values) == ["translation", "moved", "interpolated"]
    assert list(ds.source.values) == ["lcho", "grid"]
    assert ds.t_rel_error.dims == ("compared", "pitch", "bond")
    assert_cf_attrs(ds)
    assert np.all(ds.t_rel_error.sel(pitch=70.0).values == 0)  # a = a_nom, a knot: exact
    # The spline of these Gaussian gates against the gates at the pitch (measured 2e-5 and
    # 5e-5); translation keeps the nominal barrier ridge, which the pitch moves (-56 %, +191 %).
    interpolated = np.abs(ds.t_rel_error.sel(compared="interpolated").values)
    translated = np.abs(ds.t_rel_error.sel(compared="translation", pitch=[62.5, 77.5]).values)
    assert np.all(interpolated < 5e-4)
    assert np.all(translated > 0.3)
    # These gates are exactly the nominal ones moved, so moving them is exact but for the
    # spline in x (measured 1e-6).
    assert np.all(np.abs(ds.t_rel_error.sel(compared="moved").values) < 1e-4)
    assert np.all(np.abs(ds.lcho_error) < 0.05)  # n_shell = 4 would be 15 % off at 80 nm
    assert np.all(ds.t < 0) and np.all(np.diff(np.abs(ds.t.values), axis=2) < 0)
    assert ds.valid.values.all() and ds.attrs["failures"] == ""
    assert ds.attrs["stack_pitches_nm"] == [60.0, 65.0, 70.0, 75.0, 80.0, 85.0]
    assert np.all(ds.projection_weight >= 0.9)
    # Without a stack, translation alone is compared.
    alone = pitch_validation(fixed_chain, Z0, [62.5], nominal_pitch_nm=70.0, material=MAT,
                             settings=HubbardSettings(n_shell=6))
    assert list(alone.compared.values) == ["translation", "moved"]
    assert_allclose(alone.t_rel_error.values,
                    ds.t_rel_error.sel(compared=["translation", "moved"], pitch=[62.5]).values)
    # A point whose s-orbitals are not the lowest states holds no model: NaN, with its reason.
    lowest = float(ds.projection_weight.min())
    strict = pitch_validation(
        fixed_chain, Z0, [62.5, 70.0, 77.5], nominal_pitch_nm=70.0, material=MAT,
        settings=HubbardSettings(n_shell=6, min_projection_weight=lowest + 1e-9),
    )
    bad = ~strict.valid.values
    assert 0 < bad.sum() < bad.size
    assert np.isnan(strict.t.values[bad]).all() and np.isfinite(strict.t.values[~bad]).all()
    assert "s-orbital" in strict.attrs["failures"]
    with pytest.raises(ValueError, match="model chain"):
        pitch_validation(lambda a: unit_chain(a).isel(gate=[0, 1, 2]), Z0, [70.0],
                         nominal_pitch_nm=70.0, material=MAT)


def test_every_table_uses_the_settings_stencil(unit: xr.Dataset) -> None:
    """hubbard_parameters, the barrier table and the translation check take t with the
    stencil of ``settings.fd_order`` (the same t at the nominal pitch), and the two stencils
    differ visibly here."""
    t = {}
    for fd_order in (2, 4):
        settings = HubbardSettings(n_shell=6, fd_order=fd_order, coulomb="fourier")
        moved = window(unit, Z0)
        hp = hubbard_parameters(moved.potential, centres_nm=moved.centres_nm, material=MAT,
                                settings=settings)
        barrier = table_vs_barrier(unit, Z0, "B1", [Z0["B1"]], [PITCH], centres_nm=CENTRES,
                                   material=MAT, settings=settings)
        check = pitch_validation(unit_chain, Z0, [PITCH], nominal_pitch_nm=PITCH,
                                 material=MAT, settings=settings)
        t[fd_order] = hp.t_meV[0, 1]
        assert_allclose(barrier.abs_t.values.ravel(), abs(t[fd_order]), rtol=1e-9)
        assert_allclose(check.t.sel(source="lcho").values.ravel(), t[fd_order], rtol=1e-9)
        assert check.attrs["fd_order"] == fd_order
    assert abs(t[4] / t[2] - 1) > 2e-3
    with pytest.raises(ValueError, match="fd_order"):
        HubbardSettings(fd_order=3)


# ---------------------------------------------------------------- a real model design


@pytest.fixture(scope="module")
def model_unit(paper_layers) -> xr.Dataset:
    """The default model design on a coarse grid (h = 10 nm, dz = 5 nm): ~1 s of Poisson."""
    grid = LateralGrid.from_size(10.0, (600.0, 400.0))
    stack = Heterostructure(paper_layers(130.0), "gates", 70.0).grid(5.0)
    return unit_potentials(PoissonProblem(model_design(grid, pitch_nm=105.0), stack))


def test_model_design_gives_the_design_hopping(model_unit: xr.Dataset) -> None:
    """The tables' operating point (config/config.yaml, h = 5 nm): t = 0.8 meV near
    B1 = +0.72 V, 0.1 meV near +0.55 V.

    h = 10 nm is coarse (measured here -0.59 and -0.069 meV; -0.86 and -0.096 at h = 5 nm),
    so only sign and order are checked.
    """
    centres = [[-52.5, 0.0], [52.5, 0.0]]
    t = {}
    for b1 in (0.55, 0.72):
        voltages = {"B0": -2.0, "P0": 1.2, "B1": b1, "P1": 1.2, "B2": -2.0}
        w = potential_at_pitch(model_unit, voltages, centres_nm=centres, material=MAT)
        hub = hubbard_parameters(w.potential, centres_nm=w.centres_nm, material=MAT)
        assert np.all(np.isfinite(hub.U_meV)) and np.all((hub.U_meV > 5) & (hub.U_meV < 20))
        t[b1] = hub.t_meV[0, 1]
    assert -2.0 < t[0.72] < -0.3
    assert -0.3 < t[0.55] < -0.03
