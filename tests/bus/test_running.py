"""The file by which the tools find a running `slipguard up` (bus/running.py)."""

from __future__ import annotations

import json
import subprocess
import sys

from slipguard.bus.running import forget_stack, record_stack, run_dir, running_stack


def test_a_recorded_stack_is_found_by_prefix_and_forgotten(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIPGUARD_RUN_DIR", str(tmp_path))
    assert running_stack("slipguard/a") is None
    record_stack("slipguard/a", "tcp/127.0.0.1:5001")
    assert running_stack("slipguard/a") == "tcp/127.0.0.1:5001"
    assert running_stack("slipguard/b") is None  # another rig's tools do not dial it
    forget_stack("slipguard/a")
    assert running_stack("slipguard/a") is None and not list(tmp_path.iterdir())


def test_a_dead_launchers_or_a_corrupt_file_is_ignored(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIPGUARD_RUN_DIR", str(tmp_path))
    path = record_stack("slipguard/a", "tcp/127.0.0.1:5001")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    path.write_text(json.dumps({"endpoint": "tcp/127.0.0.1:5002", "pid": int(dead)}))
    assert running_stack("slipguard/a") is None  # a killed `up` left it
    forget_stack("slipguard/a")
    assert path.exists()  # not ours to remove
    path.write_text("{not json")
    assert running_stack("slipguard/a") is None
    assert run_dir() == tmp_path
