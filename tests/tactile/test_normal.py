"""Wettels' contact-normal estimate (tactile/normal.py, paper §2.5) on the simulated BioTac:
within a degree for an unsheared contact centred on the tip's electrode facet (the pad's
electrode 17 is pressed a little, as the Penn holds press it: -10 counts, median of 60),
tilted toward the pad when the skin is sheared toward it. The plane trials' flat objects show
that tilt at the friction limit (the 12-14 degree press error of an earlier
docs/report/report.md: git log -- docs/report)."""

from __future__ import annotations

import numpy as np
import pytest

from slipguard.constants import ELECTRODE_NORMALS, N_ELECTRODES, SUBSTEPS, TIP_RADIUS_M
from slipguard.messages import ContactState, Material
from slipguard.sensor.biotac import BioTacModel
from slipguard.tactile.normal import contact_normals, electrode_responses

FACET = ELECTRODE_NORMALS[6]  # electrodes 7-10 share this normal: the tip's flat facet
TOWARD_TIP = np.array([FACET[2] * -1.0, 0.0, FACET[0]])  # in the facet's plane, x-z
PAD_ELECTRODE = 16  # electrode 17, on the pad, normal (0, 0, -1): 30 degrees from the facet's
CORK = Material(name="cork", friction=0.8, texture_wavelength_m=5e-4, roughness=1.0,
                effusivity=130.0)  # fmt: skip


def _settled(fn: float, shear_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(estimate, electrode responses) after 0.4 s of a contact at the facet's centre."""
    model = BioTacModel(3)
    rows = lambda v: np.broadcast_to(np.asarray(v, float), (SUBSTEPS, 3)).tolist()  # noqa: E731
    for seq in range(40):
        frame = model.frame(ContactState(
            seq=seq, stamp_ns=seq * 10_000_000, normal_force=[fn] * SUBSTEPS,
            tangential_force=rows((0.0, 0.0, 0.0)), point=rows(TIP_RADIUS_M * FACET),
            normal=rows(-FACET), slip_velocity=rows((0.0, 0.0, 0.0)),
            motor_speed=[0.0] * SUBSTEPS, material=CORK, skin_shear=rows(shear_m),
        ))  # fmt: skip
    base = model.rest_levels[:N_ELECTRODES]
    electrodes = np.array(frame.electrodes, float)
    return contact_normals(electrodes, base), electrode_responses(electrodes, base)


def _degrees(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


@pytest.mark.parametrize("fn", [0.5, 1.4, 10.0])
def test_a_contact_centred_on_the_tip_facet_is_estimated_within_1_5_degrees(fn: float) -> None:
    """Unsheared or sheared toward the tip (away from the pad): the facet's electrodes carry
    the estimate. The pad electrode, which barely balloons (sensor/params.py balloon_floor),
    is pressed a little, at most a fifth of the facet's most; sheared, the skin's drag closes
    electrodes 1 and 11 by the tip a little."""
    for shear in (0.0, 0.8e-3):
        estimate, responses = _settled(fn, shear * TOWARD_TIP)
        assert _degrees(estimate, FACET) < 1.5
        assert responses[PAD_ELECTRODE] < 0.2 * responses[6:10].max()


def test_skin_sheared_toward_the_pad_tilts_the_estimate_toward_it() -> None:
    errors, to_pad, pad = [], [], []
    for shear in (0.0, 0.3e-3, 0.8e-3):
        estimate, responses = _settled(1.4, -shear * TOWARD_TIP)
        errors.append(_degrees(estimate, FACET))
        to_pad.append(_degrees(estimate, ELECTRODE_NORMALS[PAD_ELECTRODE]))
        pad.append(responses[PAD_ELECTRODE])
    assert errors[0] < 1.5 < 5.0 < errors[1] < errors[2]
    assert to_pad[2] < to_pad[1] < to_pad[0]  # the tilt is toward the pad electrode's normal
    assert pad[0] < pad[1] < pad[2]  # the leading side closes over the pad electrode
