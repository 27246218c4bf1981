"""Sim-to-real check: the quick models on the shared real recordings (figures computed, finite,
in [0, 1]; never that a target is met)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from slipguard.data.dataset import Trial
from slipguard.experiments import sim_to_real as s2r
from slipguard.predictor.runtime import SlipModel, load_registry
from slipguard.sensor import importers as im
from slipguard.sensor.realism import penn_phases


@pytest.fixture(scope="module")
def real(real_root: Path) -> list[Trial]:
    trials = im.import_real(real_root)
    penn = [t for t in trials if t.meta["source"] == s2r.PENN][:4]  # two trial groups
    slide = [t for t in trials if t.meta["source"] == s2r.SLIDE][:3]
    return penn + slide


@pytest.fixture(scope="module")
def models(quick_registry: Path) -> list[SlipModel]:
    """The demo's quick models (delta forest and spectral, tau 0 and 10), trained on sim only."""
    return load_registry(quick_registry)


def test_sim_to_real_config_is_the_issue_set() -> None:
    names = {(s.classifier, s.feature, tuple(s.horizons)) for s in s2r.SIM_TO_REAL.models}
    assert names == {("forest", "delta", (0, 10)), ("forest", "complex_delta", (0, 10)),
                     ("spectral", None, (0, 10))}  # fmt: skip
    assert all(s.strategy == "S2" and not s.params for s in s2r.SIM_TO_REAL.models)


def test_shift_and_judged_frames(real: list[Trial]) -> None:
    mask = np.array([0, 0, 1, 1, 0], dtype=bool)
    np.testing.assert_array_equal(s2r.shift(mask, 2), [1, 1, 0, 0, 0])
    penn, slide = real[0], real[-1]
    hold0, slide0 = s2r.judged_frames(penn, 0)
    hold10, _ = s2r.judged_frames(penn, 10)
    assert hold0.sum() > 300 and slide0.sum() > 100 and not (hold0 & slide0).any()
    assert np.flatnonzero(hold0)[0] == penn_phases(penn)["hold"].start  # the squeeze is held too
    assert (
        hold10.sum() == hold0.sum() and np.flatnonzero(hold10)[0] == np.flatnonzero(hold0)[0] - 10
    )
    s_hold, s_slide = s2r.judged_frames(slide, 0)
    assert s_slide.mean() > 0.9 and not (s_hold & s_slide).any()


def test_figures_are_computed_finite_and_shares(models: list[SlipModel], real: list[Trial]) -> None:
    scores = s2r.score_files(models, real)
    assert [s.source for s in scores] == [s2r.PENN] * 2 + [s2r.SLIDE] * 3  # fingers pooled
    for score in scores:
        assert set(score.counts) == {m.name for m in models}
        for c in score.counts.values():
            assert c.slide > 0 and 0.0 <= c.hits <= 1.0
            if score.source == s2r.PENN:
                assert c.hold > 0 and 0.0 <= c.false_alarms <= 1.0
    penn = [s for s in scores if s.source == s2r.PENN]
    assert penn[0].counts[models[0].name].hold > 2 * 300  # both fingers' holds
    assert 0.9 <= s2r.always_slip([s for s in scores if s.source == s2r.SLIDE]) <= 1.0
    payload = s2r.payload(scores)
    assert all(math.isfinite(v[m.name]["hits"]) for v in payload.values() for m in models)


def test_markdown_reports_targets_and_labels_no_evidence(
    models: list[SlipModel], real: list[Trial]
) -> None:
    text = s2r.sim_to_real_markdown(models, s2r.score_files(models, real))
    assert "## Sim-to-real check" in text and "### penn-haptics per file" in text
    assert "no evidence: always-slip scores" in text
    assert "(target <= 10.0%)" in text and "(target >= 70.0%)" in text  # whatever the figures
    for m in models:
        assert m.name in text


def _score(source: str, fa: tuple[int, int], hits: tuple[int, int]) -> s2r.FileScore:
    counts = s2r.Counts(hold_called=fa[0], hold=fa[1], slide_called=hits[0], slide=hits[1])
    return s2r.FileScore(source, f"{source}-file", {s2r.DETECTOR: counts})


def test_the_spread_over_collections_is_the_median_and_range_of_the_pooled_figures() -> None:
    """Three runs (one simulated collection each) on two Penn files of unequal length and a
    slide CSV: each run's figure is pooled over its files first (frames, not file shares),
    then median [min, max] over the runs; a median over the six files would differ."""
    runs = [
        [_score(s2r.PENN, (1, 10), (3, 10)), _score(s2r.PENN, (0, 30), (5, 30)),
         _score(s2r.SLIDE, (0, 0), (9, 10))],
        [_score(s2r.PENN, (4, 10), (10, 10)), _score(s2r.PENN, (6, 30), (26, 30)),
         _score(s2r.SLIDE, (0, 0), (10, 10))],
        [_score(s2r.PENN, (0, 10), (2, 10)), _score(s2r.PENN, (0, 30), (18, 30)),
         _score(s2r.SLIDE, (0, 0), (5, 10))],
    ]  # fmt: skip
    fa, hits = s2r.collection_figures(runs, s2r.DETECTOR, s2r.PENN)
    assert fa == [0.025, 0.25, 0.0] and hits == [0.2, 0.9, 0.5]
    # per file the shares would be fa 0.1, 0, 0.4, 0.2, 0, 0 and hits 0.3, 0.167, 1, 0.867, 0.2,
    # 0.6: medians 0.05 and 0.45, not the runs' 0.025 and 0.5
    table = s2r.collection_table(runs, [s2r.DETECTOR])
    assert "| 2.5% [0.0%, 25.0%] | 50.0% [20.0%, 90.0%] |" in table  # Penn
    assert "| – | 90.0% [50.0%, 100.0%] |" in table  # the CSV: no hold frames
    lines = s2r.collection_lines(runs, [s2r.DETECTOR])
    assert "false alarms 2.5%" in lines[0] and lines[0].endswith("**met**")
    assert "hits 50.0%" in lines[1] and lines[1].endswith("**NOT met**")
    csv_only = [[r[2]] for r in runs]
    assert "no Penn recordings" in s2r.collection_lines(csv_only, [s2r.DETECTOR])[0]
    text = s2r.collection_markdown(runs, [s2r.DETECTOR], ["a", "b", "c"])
    assert text.startswith("### Over 3 simulated collections") and "each of a, b, c" in text
    per_run = s2r.collections_payload(runs, [s2r.DETECTOR], ["a", "b", "c"])
    assert per_run[1][s2r.DETECTOR][s2r.PENN] == {"false_alarms": 0.25, "hits": 0.9}


def test_targets_need_the_default_detector(models: list[SlipModel], real: list[Trial]) -> None:
    assert s2r.DETECTOR in {m.name for m in models}
    penn = [s for s in s2r.score_files(models, real) if s.source == s2r.PENN]
    lines = s2r.target_lines(penn, [m.name for m in models])
    assert len(lines) == 2 and lines[0].startswith("- hold false alarms")
    assert lines[0].endswith(("**met**", "**NOT met**")) and "slide hits" in lines[1]
    assert "not checked" in s2r.target_lines(penn, ["other"])[0]


@pytest.mark.slow
def test_train_models_makes_the_six_models(quick_dataset: Path, tmp_path: Path) -> None:
    models = s2r.train_models(quick_dataset, tmp_path / "models")
    assert {m.card.horizon.frames for m in models} == {0, 10} and len(models) == 6
    assert s2r.DETECTOR in {m.name for m in models}


def _realism_cli(*args: str):
    """`slipguard realism` with `args` in a fresh interpreter (exit code and stderr kept)."""
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-c", "import sys; from slipguard.cli import main; sys.exit(main())",
         "realism", *args],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_realism_cli_bad_baseline_is_one_line(tmp_path: Path) -> None:
    """A bad --baseline fails at once (before collecting or training), as one line, exit 2."""
    bad = tmp_path / "realism.json"
    bad.write_text("{oops")
    for path in (bad, tmp_path / "missing.json"):
        result = _realism_cli("--baseline", str(path))
        assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
        assert str(path) in result.stderr


@pytest.mark.parametrize("n", ["0", "two"])
def test_realism_cli_refuses_a_bad_collections_count_at_once(n: str) -> None:
    """--collections is checked before any work: exit 2, one line naming the option."""
    result = _realism_cli("--collections", n)
    assert result.returncode == 2, result.stderr
    assert "--collections" in result.stderr.strip().splitlines()[-1]
