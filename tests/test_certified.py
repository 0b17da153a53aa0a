"""Targets on the effective model: trials near the targets are certified (qdlib.tuning.certified),
the card judges the pick on the certificate, the config refuses effective targets without it."""

from __future__ import annotations

import numpy as np
import pytest
from test_tuning_physics import PITCH, Filter, chain_dots

from qdlib.hubbard.certificate import ManyBodySettings, certify
from qdlib.tuning.card import simulator_card
from qdlib.tuning.certified import Certifier
from qdlib.tuning.loss import Targets
from qdlib.tuning.physics import TwoDotObjective

SETTINGS = ManyBodySettings(n_orbitals=10)
V0 = np.array([-0.05, 0.09, 0.0, 0.12, -0.05])


@pytest.fixture(scope="module")
def pick():
    dots = chain_dots(2)
    v = dots.equalised(V0, PITCH, 1e-4).voltages_V
    window, hp = dots.model_at(v, PITCH)
    cert = certify(window.potential, hp, material=dots.material,
                   fd_order=dots.hubbard.fd_order, settings=SETTINGS)
    return dots, v, hp, cert


def _targets(t: float, U: float | None = None) -> Targets:
    return Targets(t_meV=t, U_meV=U, U_tolerance=None if U is None else 0.05, model="effective")


def test_the_band_decides_which_trials_are_certified() -> None:
    c = Certifier(SETTINGS, _targets(0.5, 8.0))
    assert c.near(np.array([0.3]), np.array([9.0, 7.0]))
    assert not c.near(np.array([0.2]), np.array([9.0, 7.0]))  # t below half its target
    assert not c.near(np.array([0.5]), np.array([17.0, 8.0]))  # a U beyond twice its target
    assert Certifier(SETTINGS, _targets(0.5)).near(np.array([0.9]), np.array([40.0, 40.0]))
    with pytest.raises(ValueError, match="effective"):
        Certifier(SETTINGS, Targets(t_meV=0.5))
    with pytest.raises(ValueError, match="band"):
        Certifier(SETTINGS, _targets(0.5), band=1.0)


def test_a_trial_near_the_targets_carries_the_effective_model(pick) -> None:
    dots, v, hp, cert = pick
    t_card = abs(hp.t_meV[0, 1])
    near = TwoDotObjective(dots=dots, svm=Filter(1.0),
                           certifier=Certifier(SETTINGS, _targets(t_card)))(v, PITCH)
    far = TwoDotObjective(dots=dots, svm=Filter(1.0),
                          certifier=Certifier(SETTINGS, _targets(10 * t_card)))(v, PITCH)
    plain = TwoDotObjective(dots=dots, svm=Filter(1.0))(v, PITCH)
    assert near.certified and near.accepted and not far.certified
    np.testing.assert_allclose(near.t_meV, [cert.effective.model.t_meV[0, 1]], rtol=1e-9)
    np.testing.assert_allclose(near.U_meV, cert.effective.model.U_meV, rtol=1e-9)
    np.testing.assert_allclose(far.t_meV, plain.t_meV, rtol=0)
    # J of two dots: the device's singlet-triplet splitting.
    E, S = cert.device.energies_meV, cert.device.spin
    assert near.J_meV[0] == pytest.approx(E[S == 1][0] - E[S == 0][0], rel=1e-9)
    # The correlated (2,0) state lowers U: the effective U lies below the card's.
    assert np.all(near.U_meV < plain.U_meV)


def test_the_card_judges_effective_targets_on_the_certificate(pick) -> None:
    dots, v, _, cert = pick
    t_eff = abs(cert.effective.model.t_meV[0, 1])
    U_eff = float(np.mean(cert.effective.model.U_meV))
    card, _ = simulator_card(dots, v, PITCH, targets=_targets(t_eff, U_eff), manybody=SETTINGS)
    assert card["targets_on"] == "effective" and card["meets_targets"]
    assert card["t_rel_error"][0] == pytest.approx(0, abs=1e-6)
    # 3 % off the effective t: missed (tolerance 1 %), with that error.
    off, _ = simulator_card(dots, v, PITCH, targets=_targets(1.03 * t_eff, U_eff),
                            manybody=SETTINGS)
    assert not off["meets_targets"]
    assert off["t_rel_error"][0] == pytest.approx(1 - 1 / 1.03, rel=1e-6)  # |t/t~ - 1|
    # The same targets on the card's model miss: its U is the uncorrelated one.
    on_card = Targets(t_meV=t_eff, U_meV=U_eff, U_tolerance=0.01)
    assert not simulator_card(dots, v, PITCH, targets=on_card)[0]["meets_targets"]
    with pytest.raises(ValueError, match="many-body certificate"):
        simulator_card(dots, v, PITCH, targets=_targets(t_eff))


def test_effective_targets_without_the_manybody_block_are_refused_up_front() -> None:
    from qdlib.config import PROJECT_ROOT, ConfigError, effective, overlay, read

    user = read(PROJECT_ROOT / "config" / "test.yaml")
    user["bo"]["studies"]["tiny"]["target_model"] = "effective"
    user = overlay(user, {"manybody": None})
    with pytest.raises(ConfigError) as err:
        effective(user)
    assert str(err.value).count("config error") == 1
    assert "'bo.studies.tiny.target_model'" in str(err.value) and "manybody" in str(err.value)


def test_effective_targets_on_an_array_beyond_four_dots_are_refused() -> None:
    from qdlib.config import PROJECT_ROOT, ConfigError, effective, read

    user = read(PROJECT_ROOT / "config" / "test.yaml")
    user["designs"]["plaquette"]["shape"] = [2, 3]
    user["bo"]["studies"]["plaq"]["target_model"] = "effective"
    with pytest.raises(ConfigError, match=r"'bo\.studies\.plaq\.target_model'.*6 dots"):
        effective(user)


def test_arrays_get_the_two_site_exchange_of_their_effective_bonds() -> None:
    """J of a certified array bond: the singlet-triplet gap of the bond's two-site effective
    model with V and X, against the closed form of a symmetric pair."""
    from types import SimpleNamespace

    from qdlib.hubbard.lattice_model import extended_hubbard
    from qdlib.tuning.certified import _exchange

    t, U, V, X = -0.3, 8.0, 2.0, 0.01
    h = np.zeros((3, 3))
    h[0, 1] = h[1, 0] = h[1, 2] = h[2, 1] = t
    Vm, Xm = np.zeros((3, 3)), np.zeros((3, 3))
    for i, j in ((0, 1), (1, 2)):
        Vm[i, j] = Vm[j, i] = V
        Xm[i, j] = Xm[j, i] = X
    model = extended_hubbard(h, [U] * 3, Vm, Xm)
    cert = SimpleNamespace(n_sites=3, effective=SimpleNamespace(model=model))
    J = _exchange(cert, (np.array([0, 1]), np.array([1, 2])))
    # Two sites: T at V - X; singlets S11 (V + X) and S(20)+S(02) (U + X) mixed by 2t.
    d = U - V
    closed = (V - X) - (V + X + d / 2 - np.sqrt(d * d / 4 + 4 * t * t))
    np.testing.assert_allclose(J, closed, rtol=1e-10)
