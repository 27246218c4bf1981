"""Penn phase segmentation (`realism.penn_phases`) on the shared Penn recordings and by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slipguard.constants import FRAME_HZ, P_THRESH_COUNTS
from slipguard.data import dataset
from slipguard.sensor import importers as im
from slipguard.sensor import realism as rz


@pytest.fixture(scope="module")
def penn(real_root: Path) -> list[dataset.Trial]:
    return [t for t in im.import_real(real_root) if t.meta["source"] == "penn-haptics"]


def test_every_penn_trial_has_one_hold_then_one_slide(penn: list[dataset.Trial]) -> None:
    assert len(penn) == 60
    for trial in penn:
        phases = rz.penn_phases(trial)
        names = list(phases)
        assert set(names) <= set(rz.PENN_PHASES) and {"rest", "hold", "slide"} <= set(names)
        assert names == [p for p in rz.PENN_PHASES if p in phases]  # in time order
        bounds = [(s.start, s.stop) for s in phases.values()]
        assert all(a <= b for a, b in bounds) and all(
            prev[1] <= nxt[0] for prev, nxt in zip(bounds, bounds[1:], strict=False)
        )
        hold, slide = phases["hold"], phases["slide"]
        assert hold.stop == slide.start  # the slide begins where the hold ends
        hold_s, slide_s = (hold.stop - hold.start) / FRAME_HZ, (slide.stop - slide.start) / FRAME_HZ
        assert 8.0 <= hold_s <= 16.0, (trial.meta["id"], hold_s)  # README: ~1400-2550
        assert 3.0 <= slide_s <= 7.0, (trial.meta["id"], slide_s)  # README: ~2550-3000
        pdc = trial.tared()[:, -3]
        touching = pdc[phases["rest"]] >= P_THRESH_COUNTS
        assert not rz.long_runs(touching, rz.MIN_CONTACT_RUN).any()  # blips, no contact
        assert np.median(pdc[hold]) > 4 * P_THRESH_COUNTS  # a real squeeze


def test_the_slide_is_where_the_electrodes_change(penn: list[dataset.Trial]) -> None:
    for trial in penn[::9]:
        phases = rz.penn_phases(trial)
        rate = rz.electrode_change(trial.tared())
        quiet_hold = rate[phases["hold"]][-300:]  # the settled end of the hold
        assert np.median(rate[phases["slide"]]) > 2 * np.median(quiet_hold)


def test_fingers_of_one_group_agree(penn: list[dataset.Trial]) -> None:
    """Both fingers of a PR2 grasp start sliding together (within 0.2 s)."""
    for f0, f1 in zip(penn[::2], penn[1::2], strict=True):
        assert f0.meta["group"] == f1.meta["group"]
        onsets = [rz.penn_phases(t)["slide"].start for t in (f0, f1)]
        assert abs(onsets[0] - onsets[1]) <= 0.2 * FRAME_HZ


def test_no_contact_is_a_one_line_phase_error(penn: list[dataset.Trial]) -> None:
    trial = penn[0]
    flat = dataset.Trial(
        meta={**trial.meta, "id": "flat"}, electrodes=trial.electrodes[:50], pac=trial.pac[:50],
        pdc=trial.pdc[:50], tdc=trial.tdc[:50], tac=trial.tac[:50], baseline=trial.baseline,
        tip_position=trial.tip_position[:50], label=trial.label[:50],
    )  # fmt: skip
    with pytest.raises(rz.PhaseError, match="flat: no contact"):
        rz.penn_phases(flat)


def test_runs_and_electrode_change() -> None:
    assert rz.runs(np.array([0, 1, 1, 0, 1], dtype=bool)) == [(1, 3), (4, 5)]
    assert rz.runs(np.zeros(3, dtype=bool)) == []
    x = np.zeros((40, 44))
    x[10:, :19] = 19.0  # every electrode steps by 19 counts at frame 10
    rate = rz.electrode_change(x, window=5)
    assert (rate[:10] == 0).all() and (rate[10:15] == 19).all() and (rate[15:] == 0).all()


def test_the_penn_contact_class_is_the_squeeze_the_simulated_trial_has(penn) -> None:
    """The tap and the second squeeze press harder than the squeeze's target (tared Pdc
    ~240-385 counts): the contact class keeps the squeeze's press, hold and slide only."""
    for trial in penn[::7]:
        phases, classes = rz.penn_phases(trial), rz.frame_classes(trial)
        squeeze = np.zeros(trial.n_frames, bool)
        squeeze[phases["hold"].start : phases["slide"].stop] = True
        np.testing.assert_array_equal(classes["contact"], squeeze)
        pdc = trial.tared()[:, -3]
        others = [pdc[phases[p]].max() for p in ("tap", "second_squeeze") if p in phases]
        assert others and max(others) > np.percentile(pdc[squeeze], 95)
