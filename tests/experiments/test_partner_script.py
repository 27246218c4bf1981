"""Scripted partner responses: one frame per partner move, or for as long as it moves."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from slipguard.arm.partner import PartnerArmCore, PartnerScenario
from slipguard.experiments.partner_script import (
    PartnerScript,
    PartnerScriptCampaign,
    drops_by_mode,
    partner_script_check,
    partner_script_trials,
)
from slipguard.experiments.store import ResultStore


@pytest.fixture(scope="module")
def arm():
    core = PartnerArmCore(PartnerScenario(seed=2))
    yield core
    core.close()


def test_onset_says_slip_once_per_move_and_sustained_while_the_hand_moves(arm):
    frames = range(arm.squeeze_frame + len(arm.trajectory.offset))
    onset = np.array([PartnerScript(arm, "onset").said(k) for k in frames])
    sustained = np.array([PartnerScript(arm, "sustained").said(k) for k in frames])
    np.testing.assert_array_equal(np.flatnonzero(onset), arm.move_onsets)
    moving = np.abs(np.diff(arm.trajectory.offset[:, 0])) > 0
    np.testing.assert_array_equal(np.flatnonzero(sustained), np.flatnonzero(moving) + 1
                                  + arm.squeeze_frame)  # fmt: skip
    assert sustained.sum() > 10 * onset.sum() / 2  # moves last 10-50 frames
    assert not onset[: arm.squeeze_frame].any() and not sustained[: arm.squeeze_frame].any()


def test_sessions_pair_the_responders_and_the_check_reads_the_drops():
    planned = partner_script_trials(PartnerScriptCampaign(sessions=3))
    assert [p.feature for p in planned] == ["onset", "sustained"] * 3
    assert len({p.spec.seed for p in planned}) == 3
    cells = [("onset", True), ("onset", True), ("sustained", False), ("sustained", False)]
    rows = [{"feature": m, "dropped": d} for m, d in cells]
    assert drops_by_mode(rows) == {"onset": (2, 2), "sustained": (0, 2)}
    assert partner_script_check(rows)[2] == "agrees"
    rows[2]["dropped"] = True
    assert partner_script_check(rows)[2] == "does not agree"
    with pytest.raises(ValueError, match="responder"):
        PartnerScriptCampaign(modes=["burst"])


@pytest.mark.slow
def test_the_cli_runs_and_stores_the_sessions(tmp_path):
    config = tmp_path / "ps.toml"
    config.write_text("sessions = 1\nsession_s = 1.5\n")
    cmd = [sys.executable, "-m", "slipguard", "experiment", "partner-script", "--out",
           str(tmp_path / "ps"), "--config", str(config)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = ResultStore(tmp_path / "ps" / "partner-script").rows()
    assert sorted(r["feature"] for r in rows) == ["onset", "sustained"]
    assert "| onset |" in done.stdout and "| sustained |" in done.stdout
