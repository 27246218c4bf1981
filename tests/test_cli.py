"""The rough edges a new user hit at the command line: each is one line that names the
problem and exit 2, in the command's own words (issue 17)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from slipguard.cli import main


def test_a_misspelt_option_prints_the_commands_usage_not_the_top_levels(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["demo", "--trails", "3"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert err.startswith("usage: slipguard demo ") and "--trials" in err, err
    assert err.splitlines()[-1] == "slipguard demo: error: unrecognized arguments: --trails 3"


def test_report_without_any_stored_campaign_is_an_error_not_an_empty_report(tmp_path, capsys):
    out = tmp_path / "report.md"
    rc = main(["report", "--plane", str(tmp_path / "nope"), "--partner", str(tmp_path / "no"),
               "--window", str(tmp_path / "no"), "--partner-script", str(tmp_path / "no"),
               "--out", str(out)])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert err.count("\n") == 0 and f"--plane {tmp_path / 'nope'}" in err, err


def test_up_with_a_wrong_config_key_says_so_once_before_starting_anything(tmp_path):
    config = tmp_path / "stack.toml"
    config.write_text("[predictor]\nbogus = 1\n")
    run = subprocess.run([sys.executable, "-m", "slipguard", "up", "--config", str(config)],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 2 and run.stdout == "", run.stdout
    assert run.stderr.strip().splitlines() == [
        f"slipguard up: error: {config}: Object contains unknown field `bogus` - at `$.predictor`"
    ]


SPAWNED = """
import multiprocessing as mp
def load(_):
    import slipguard.arm.world
    return "done"
if __name__ == "__main__":
    import slipguard.arm.world
    with mp.get_context("spawn").Pool(1) as pool:  # as collect's and the campaigns' workers
        print(*pool.map(load, [0]))
"""


def test_importing_the_simulator_prints_nothing_into_the_users_output(tmp_path):
    script = tmp_path / "spawned.py"
    script.write_text(SPAWNED)
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, cwd=Path(__file__).parent)  # fmt: skip
    assert run.returncode == 0 and run.stdout == "done\n", run.stdout
    assert "pybullet" not in run.stderr, run.stderr


def test_a_campaign_joins_stacks_named_by_endpoint_and_prefix(capsys):
    from slipguard.cli.experiment import joined

    assert joined("tcp/10.0.0.2:7447@slipguard/lab2") == ("tcp/10.0.0.2:7447", "slipguard/lab2")
    assert joined("tcp/10.0.0.2:7447") == ("tcp/10.0.0.2:7447", "slipguard/sim")
    for bad, why in (("10.0.0.2:7447", "an endpoint like tcp/"), ("tcp/h:1@lab/*", "chunk")):
        with pytest.raises(SystemExit):
            main(["experiment", "plane", "--join", bad])
        err = capsys.readouterr().err.splitlines()[-1]
        assert err.startswith(f"slipguard experiment plane: error: argument --join: '{bad}'")
        assert why in err, err


def test_a_misspelt_option_of_a_subcommand_prints_that_subcommands_usage(capsys):
    with pytest.raises(SystemExit):
        main(["experiment", "plane", "--quik"])
    err = capsys.readouterr().err
    assert err.startswith("usage: slipguard experiment plane ")
    assert (
        err.splitlines()[-1] == "slipguard experiment plane: error: unrecognized arguments: --quik"
    )


@pytest.mark.parametrize(
    ("extra", "named"),
    [(["--scenario", "partner"], "--scenario"), (["--trials", "3"], "--trials"),
     (["--seconds", "0"], "--seconds")],
)  # fmt: skip
def test_a_continuous_run_refuses_options_that_cannot_apply_before_dialling(extra, named, capsys):
    rc = main(["trial", "--continuous", "--connect", "tcp/127.0.0.1:1", *extra])  # nobody there
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and named in err, err
