"""The reaction window: a scripted trigger starts eq. (11) d frames into the exit of a real
fixed-plane trial (pybullet, the BioTac model, the Stabilizer), stored and resumed like the
campaigns, and reported next to them."""

import subprocess
import sys

import msgspec
import numpy as np
import pytest

from slipguard.experiments.campaigns import PlaneCampaign, plane_trials
from slipguard.experiments.report import window_why
from slipguard.experiments.store import ResultStore
from slipguard.experiments.window import (
    WindowCampaign,
    run_window_trial,
    window_table,
    window_trials,
)
from slipguard.messages import LEGACY_PHYSICS, RigPhysics
from slipguard.skin_mechanics import TIP_LAWS

BOX = WindowCampaign(objects=["box"], delays=[1, 20], trials=1, trial_max_s=1.5)


def test_the_trials_share_the_plane_campaigns_exits_and_seeds():
    window = window_trials(WindowCampaign(objects=["ball", "tape"], delays=[2, 5], trials=3))
    plane = plane_trials(PlaneCampaign(objects=["ball", "tape"], trials=3))
    exits = {(p.spec.object, p.repetition): (p.spec.seed, p.spec.exit_velocity) for p in plane}
    assert len(window) == 2 * 3 * 2
    for p in window:
        assert (p.spec.seed, p.spec.exit_velocity) == exits[p.spec.object, p.repetition]
    assert sorted({p.tau for p in window}) == [2, 5]


def test_stabilization_starts_exactly_delay_frames_into_the_exit():
    spec = window_trials(BOX)[0].spec
    trace = run_window_trial(spec, delay=3)
    modes = [c.mode for c in trace.commands]
    exit_at, stab_at = modes.index("exit"), modes.index("stabilize")
    assert stab_at - exit_at == 3
    slips = [p.slip for p in trace.predictions]
    seqs = [p.seq for p in trace.predictions]
    assert not any(s for s, q in zip(slips, seqs, strict=True) if q < stab_at)
    assert all(s for s, q in zip(slips, seqs, strict=True) if q >= stab_at)  # sustained
    exit_cmds = np.array([c.linear for c in trace.commands[exit_at:stab_at]])
    np.testing.assert_allclose(exit_cmds, np.tile(spec.exit_velocity, (3, 1)))


@pytest.mark.parametrize("law", sorted(TIP_LAWS))
def test_the_box_is_held_by_a_prompt_reaction_and_dropped_by_a_late_one(law):
    physics = RigPhysics(tip_law=law)
    prompt, late = window_trials(msgspec.structs.replace(BOX, physics=physics))
    assert prompt.spec.physics == late.spec.physics == physics
    assert (prompt.tau, late.tau) == (1, 20)
    held = run_window_trial(prompt.spec, prompt.tau).result
    lost = run_window_trial(late.spec, late.tau).result
    assert not held.dropped and held.end == "done"
    assert lost.dropped and lost.end == "dropped"


def run_cli(out, config):
    cmd = [sys.executable, "-m", "slipguard", "experiment", "window", "--out", str(out),
           "--config", str(config), "--workers", "2"]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_the_cli_stores_resumes_and_reports(tmp_path):
    config = tmp_path / "window.toml"
    config.write_text('objects = ["box"]\ndelays = [1, 20]\ntrials = 1\ntrial_max_s = 1.5\n')
    first = run_cli(tmp_path / "w", config)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "2 trials, 0 stored, 2 to run" in first.stdout
    store = ResultStore(tmp_path / "w" / "window")
    assert window_table(store.rows()) == {("box", 1): (1, 1), ("box", 20): (0, 1)}
    again = run_cli(tmp_path / "w", config)
    assert "2 stored, 0 to run" in again.stdout and len(store.rows()) == 2
    config.write_text('objects = ["box"]\ndelays = [1, 5]\n')
    other = run_cli(tmp_path / "w", config)
    assert other.returncode != 0 and "other settings" in other.stderr
    text = window_why(store.root, [{"dropped": False}, {"dropped": True}], model_delay=1.0)
    assert (
        "| box | 1/1 | 0/1 |" in text and "holds 1/1 (100 %) at d = 1; 0/1 (0 %) at d = 20" in text
    )
    assert "held 1/2 (50 %)" in text and "nothing to win" in text
    assert "could still gain" in window_why(store.root, [{"dropped": False}], model_delay=3.0)
    assert "another rig" not in text  # window and campaign both on the default rig
    pays = window_why(store.root, [{"dropped": False}], 1.0, per_horizon={0: 20.0, 20: 1.0})
    assert "react a median 20 (tau_f 0), 1 (tau_f 20) frames" in pays
    assert ("a longer horizon pays: the detectors react 20 frames in, where a sustained "
            "response holds 0/1 (0 %) at d = 20, the tau_f 20 models 1, where it holds 1/1 "
            "(100 %) at d = 1") in pays  # fmt: skip
    late = window_why(store.root, [{"dropped": False}], 1.0, per_horizon={0: 20.0, 20: 20.0})
    assert "the detectors react 20 frames in" in late and "reacts no earlier" in late
    flagged = window_why(store.root, [{"dropped": False}], 1.0, plane_physics=LEGACY_PHYSICS)
    assert "ran on another rig (tip law biotac-fem, 50 ms servo lag, Pdc map biotac-fem) than " \
           "the campaign (tip law hertz, no lag, Pdc map tanh, sensor model unrecorded)" \
           in flagged  # fmt: skip
