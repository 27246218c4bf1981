"""The README's main command: `slipguard demo` collects, trains, starts the stack as processes,
runs fixed-plane trials with prediction and detection and prints the success table."""

import re
import subprocess
import sys


def test_demo_runs_trials_through_the_stack_and_prints_the_table(tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "slipguard", "demo", "--out", str(out), "--trials", "1",
           "--objects", "box"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    row = r"^\| (\S+) \((prediction|detection)[^|]*\| (\w+) \| (\d) / (\d) \|"
    rows = re.findall(row, done.stdout, re.M)
    assert {(m, obj) for m, _, obj, _, _ in rows} == {
        ("delta-forest-t10-S2", "box"), ("delta-forest-t10-S2", "all"),
        ("delta-forest-t00-S2", "box"), ("delta-forest-t00-S2", "all"),
    }  # fmt: skip
    assert all(n == "1" for *_, n in rows)
    assert "| exit to slip said (frames) | lead on sliding (frames) |" in done.stdout
    timing = re.findall(
        r"^\|[^|]*\| box \|[^|]*\|[^|]*\| ([^|]*) \| ([^|]*) \|$", done.stdout, re.M
    )
    assert len(timing) == 2 and all(re.fullmatch(r"[+-]\d+ \(n=1\)|-", c.strip())
                                    for row in timing for c in row)  # fmt: skip
    assert "2 trials ({'done': 2})" in done.stdout  # both ended by the controller's §3.6 rules
    log = (out / "stack.log").read_text()
    for service in ("sensor", "predictor", "controller", "arm"):
        assert f"started {service} pid" in log
    assert "trial 1 ended (done)" in log
    # a second run reuses the dataset and models
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "collecting" not in again.stdout


def test_kept_models_of_another_rig_are_refused_with_the_rigs_named(quick_registry, tmp_path):
    """A `runs/demo` made before the default rig changed holds models of the old rig."""
    import json
    import shutil

    import msgspec
    import pytest

    from slipguard.config.files import QUICK_COLLECT
    from slipguard.errors import UserError
    from slipguard.tools.demo import prepare

    shutil.copytree(quick_registry, tmp_path / "models")
    (tmp_path / "dataset").mkdir()
    manifest = json.loads((quick_registry.parent / "dataset" / "manifest.json").read_text())
    (tmp_path / "dataset" / "manifest.json").write_text(json.dumps(manifest))
    assert prepare(tmp_path, QUICK_COLLECT) == tmp_path / "models"  # the same rig: kept
    del manifest["config"]["physics"]  # written before the key: the Hertz tip, no lag
    (tmp_path / "dataset" / "manifest.json").write_text(json.dumps(manifest))
    rigs = (
        r"another rig \(tip law hertz, no lag, Pdc map tanh, sensor model unrecorded\) than "
        r"the demo runs \(tip law biotac-fem, 50"
    )
    with pytest.raises(UserError, match=rigs):
        prepare(tmp_path, QUICK_COLLECT)
    manifest["config"]["physics"] = msgspec.to_builtins(QUICK_COLLECT.physics)
    del manifest["config"]["physics"]["sensor"]  # written before stores named their sensor
    (tmp_path / "dataset" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(UserError, match=r"Pdc map biotac-fem, sensor model unrecorded\) than"):
        prepare(tmp_path, QUICK_COLLECT)
