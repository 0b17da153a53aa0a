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
    # The same targets on the card's model miss: its U is the uncorrelated one.
    on_card = Targets(t_meV=t_eff, U_meV=U_eff, U_tolerance=0.01)
    assert not simulator_card(dots, v, PITCH, targets=on_card)[0]["meets_targets"]
    with pytest.raises(ValueError, match="many-body certificate"):
        simulator_card(dots, v, PITCH, targets=_targets(t_eff))


def test_effective_targets_without_the_manybody_block_are_refused_up_front() -> None:
    from qdlib.config import PROJECT_ROOT, ConfigError, effective, overlay, read

    user = overlay(read(PROJECT_ROOT / "config" / "test.yaml"), {"manybody": None})
    with pytest.raises(ConfigError) as err:
        effective(user)
    assert str(err.value).count("config error") == 1
    assert "'bo.studies.plaq.target_model'" in str(err.value) and "manybody" in str(err.value)
