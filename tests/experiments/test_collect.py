"""Simulated collection end to end: determinism, resume, label sanity, CLI errors."""

import json
import subprocess
import sys

import msgspec
import numpy as np
import pytest

from slipguard.config.files import CollectConfig
from slipguard.constants import (
    ADC_MAX,
    FRAME_HZ,
    LABEL_NO_CONTACT,
    LABEL_SLIP,
    LABEL_STATIC,
    STATIC_HOLD_S,
)
from slipguard.controller.procedures import DESIGNED_LOOP, PD_LOOP
from slipguard.data.dataset import load_dataset, read_manifest
from slipguard.experiments.collect import collect, collect_trial, plan_trials
from slipguard.messages import RigPhysics

SOFT_LAGGED = RigPhysics(tip_law="biotac-fem", servo_lag_s=0.05)
HERTZ_NO_LAG = RigPhysics(tip_law="hertz", servo_lag_s=0.0, pdc_law="tanh")  # the legacy rig
SMALL = CollectConfig(objects=["box", "ball"], target_pdc=[50.0], repetitions=2)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    collect(out, seed=7, config=SMALL, workers=2, progress=False)
    return out


def test_plan_matches_paper_counts():
    specs = plan_trials(CollectConfig(), seed=0)
    assert len(specs) == 420
    assert len({s.id for s in specs}) == 420
    per_group = {}
    for s in specs:
        per_group.setdefault(s.group, []).append(s.split)
    assert len(per_group) == 7 * 2 * 3
    assert all(sorted(v) == ["test"] * 3 + ["train"] * 7 for v in per_group.values())


def test_same_seed_gives_byte_identical_dataset(dataset, tmp_path):
    collect(tmp_path, seed=7, config=SMALL, workers=1, progress=False)
    files = sorted(p.relative_to(dataset) for p in dataset.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    for rel in files:
        assert (dataset / rel).read_bytes() == (tmp_path / rel).read_bytes(), rel


def test_other_seed_differs(dataset):
    spec = plan_trials(SMALL, seed=7)[0]
    a = collect_trial(spec, 7, SMALL)
    b = collect_trial(spec, 8, SMALL)
    assert not np.array_equal(a.pac[:50], b.pac[:50])


def test_values_in_12_bit_range_and_labels_sane(dataset):
    trials = load_dataset(dataset)
    manifest = read_manifest(dataset)
    assert manifest["complete"] and len(trials) == 8
    for t in trials:
        for ch in (t.electrodes, t.pac, t.pdc, t.tdc, t.tac):
            assert ch.dtype == np.uint16 and ch.max() <= ADC_MAX
        assert t.meta["reached_target"], t.meta["id"]
        contact = t.label != LABEL_NO_CONTACT
        if t.meta["procedure"] == "static":
            # static trials: held for STATIC_HOLD_S, and almost all contact frames are static
            # (descent/retreat excepted)
            assert contact.sum() >= STATIC_HOLD_S * FRAME_HZ, t.meta["id"]
            assert (t.label == LABEL_STATIC).sum() > 0.7 * contact.sum(), t.meta["id"]
            assert t.slip_speed[contact].mean() < 5e-3
        else:
            # a slip trial slides until contact is lost: on the ball, the finger sliding over
            # the sphere can leave it within ~50 frames (13 slip frames of 48 in contact here)
            assert (t.label == LABEL_SLIP).sum() >= 10, t.meta["id"]
            assert np.median(t.slip_speed[t.label == LABEL_SLIP]) > 5e-3


def test_interrupted_collection_resumes_to_the_same_bytes(dataset, tmp_path):
    collect(tmp_path, seed=7, config=SMALL, workers=1, progress=False)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    # simulate a kill: one trial never finished, another finished but was not yet recorded
    lost, unrecorded = manifest["trials"][0], manifest["trials"][1]
    (tmp_path / lost["file"]).unlink()
    manifest["trials"] = manifest["trials"][2:]
    manifest["complete"] = False
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    again = collect(tmp_path, seed=7, config=SMALL, workers=1, progress=False)
    assert {e["id"] for e in again["trials"]} >= {lost["id"], unrecorded["id"]}
    assert (tmp_path / "manifest.json").read_bytes() == (dataset / "manifest.json").read_bytes()


def test_resume_refuses_another_seed(dataset):
    from slipguard.data.dataset import DatasetError

    with pytest.raises(DatasetError, match="seed"):
        collect(dataset, seed=8, config=SMALL, workers=1, progress=False)


def test_a_dataset_recorded_before_its_sensor_was_named_does_not_resume(tmp_path):
    """A manifest without `physics` ran the legacy rig, one without `physics.sensor` an
    unrecorded sensor: neither resumes under the default config (it would mix two sensors)."""
    from slipguard.data.dataset import DatasetError
    from slipguard.messages import UNRECORDED_SENSOR, decode_stored

    one = msgspec.structs.replace(SMALL, objects=["box"], repetitions=1, procedures=["static"])
    collect(tmp_path, seed=7, config=one, workers=1, progress=False)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert decode_stored(manifest["config"], CollectConfig) == one  # as recorded: resumes
    for lost in ("sensor", "physics"):
        config = json.loads(json.dumps(manifest["config"]))
        if lost == "sensor":
            del config["physics"]["sensor"]  # as written before the key
        else:
            del config["physics"]
        assert decode_stored(config, CollectConfig).physics.sensor == UNRECORDED_SENSOR
        (tmp_path / "manifest.json").write_text(json.dumps({**manifest, "config": config}))
        with pytest.raises(DatasetError, match="another config"):
            collect(tmp_path, seed=7, config=one, workers=1, progress=False)


@pytest.mark.parametrize("physics", [RigPhysics(), HERTZ_NO_LAG], ids=["fem", "legacy"])
def test_a_dataset_of_another_survey_loop_does_not_resume(tmp_path, physics):
    """A manifest without `survey_loop` ran eq. (10)'s PD loop: unfinished on the FE rig, which
    now runs the designed loop, it does not resume (it would mix two loops' trials), nor does
    one naming another loop; on a legacy rig, which still runs the PD loop, it does. A finished
    dataset mixes nothing and is read whatever its loop."""
    from slipguard.data.dataset import DatasetError

    one = msgspec.structs.replace(SMALL, objects=["box"], repetitions=1, procedures=["static"],
                                  physics=physics)  # fmt: skip
    collect(tmp_path, seed=7, config=one, workers=1, progress=False)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["survey_loop"] in (PD_LOOP, DESIGNED_LOOP)
    for stored in (None, "pid-designed-1"):
        written = {k: v for k, v in manifest.items() if k != "survey_loop"}
        if stored:
            written["survey_loop"] = stored
        (tmp_path / "manifest.json").write_text(json.dumps({**written, "complete": True}))
        assert collect(tmp_path, seed=7, config=one, workers=1, progress=False)["complete"]
        (tmp_path / "manifest.json").write_text(json.dumps({**written, "complete": False}))
        if physics == HERTZ_NO_LAG and stored is None:
            assert collect(tmp_path, seed=7, config=one, workers=1, progress=False)["complete"]
        else:
            with pytest.raises(DatasetError, match=f"{stored or 'pd-lag-scaled'} survey loop"):
                collect(tmp_path, seed=7, config=one, workers=1, progress=False)


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "slipguard", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_bad_config_key_is_one_line_error(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('objects = ["box"]\nrepetition = 2\n')
    result = run_cli("collect", "--out", str(tmp_path / "o"), "--config", str(cfg))
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "repetition" in result.stderr


def test_cli_help_explains():
    result = run_cli("collect", "--help")
    assert result.returncode == 0 and "--quick" in result.stdout and "resumes" in result.stdout


def test_realism_report_on_simulated_and_real(dataset, tmp_path, real_root):
    """Two training datasets (the same trials under two names): the sim-to-real figures of
    the first, and the section over both, whose first run pools sim_to_real.json's files."""
    import shutil

    twin = tmp_path / "twin"
    shutil.copytree(dataset, twin)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "sim_to_real_collections.json").write_text("stale")
    result = run_cli("realism", "--dataset", str(dataset), "--train-dataset", str(dataset),
                     "--train-dataset", str(twin), "--real", str(real_root),
                     "--out", str(tmp_path / "r"))  # fmt: skip
    assert result.returncode == 0, result.stderr
    text = (tmp_path / "r" / "realism.md").read_text()
    assert "simulated trials at 50 tared counts (dataset" in text  # the training loads named
    assert "### Over 2 simulated collections" in text
    runs = json.loads((tmp_path / "r" / "sim_to_real_collections.json").read_text())
    assert [r["collection"] for r in runs] == [str(dataset), str(twin)]
    files = json.loads((tmp_path / "r" / "sim_to_real.json").read_text())
    model = next(k for k in runs[0] if k != "collection")
    penn = [f[model] for f in files.values() if f["source"] == "penn-haptics"]
    hits = sum(f["hits"] * f["slide_frames"] for f in penn) / sum(f["slide_frames"] for f in penn)
    assert runs[0][model]["penn-haptics"]["hits"] == pytest.approx(hits)
    assert runs[1] == runs[0] | {"collection": str(twin)}  # the same trials, the same figures
    assert "pac_rest_frame_std" in text and "| sim" in text.replace("sim median", "| sim")
    assert "minus in `docs/report/realism/realism.json`" in text  # the checkout's, no machine path
    for png in ("traces_sim.png", "compare_penn-haptics.png", "compare_biotac-slide.png"):
        assert (tmp_path / "r" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_import_real_writes_a_loadable_dataset(tmp_path, real_root):
    result = run_cli("import-real", "--real", str(real_root), "--out", str(tmp_path / "real"))
    assert result.returncode == 0, result.stderr
    trials = load_dataset(tmp_path / "real")
    sources = {t.meta["source"] for t in trials}
    assert sources == {"penn-haptics", "biotac-slide"} and len(trials) == 90


def test_a_random_settle_moves_the_slip_onset_after_the_press():
    """With settle_frames_max the survey starts a random number of frames after the press
    settles, so the onset's distance from the press is no schedule a model could count."""
    import msgspec

    from slipguard.config.files import QUICK_COLLECT
    from slipguard.constants import SETTLE_FRAMES
    from slipguard.experiments.collect import collect_trial, plan_trials
    from slipguard.predictor.evaluation.lead import approach_start
    from slipguard.tactile.labels import slip_onset

    spec = next(s for s in plan_trials(QUICK_COLLECT, 0) if s.procedure == "slip")
    fixed = collect_trial(spec, 0, QUICK_COLLECT)
    assert fixed.meta["settle_frames"] == SETTLE_FRAMES
    # One survey speed: the slide's ramp (survey.py) reaches the skin's stick travel later at a
    # lower speed, which would add its own spread to the onset.
    wide = msgspec.structs.replace(QUICK_COLLECT, settle_frames_max=60, survey_speed_min=0.03,
                                   survey_speed_max=0.03)  # fmt: skip
    settles, lengths = [], []
    for seed in range(8):
        t = collect_trial(spec, seed, wide)
        onset = slip_onset(t.label)
        settles.append(t.meta["settle_frames"])
        lengths.append(onset - approach_start(t.label, onset))
    settles, lengths = np.array(settles), np.array(lengths)
    assert np.all((settles >= SETTLE_FRAMES) & (settles <= 60)) and np.ptp(settles) >= 10
    slope = np.polyfit(settles, lengths, 1)[0]
    assert 0.8 <= slope <= 1.2, (settles, lengths)  # a frame more of settle, one of approach
    assert np.ptp(lengths - settles) <= 8  # the rest is the press's tail, a few frames apart


def test_a_rig_without_the_simulators_truth_records_nan_and_refuses_sliding_labels():
    from slipguard.arm.factory import arm_core
    from slipguard.controller.factory import controller_core
    from slipguard.data.dataset import DatasetError
    from slipguard.experiments.collect import (
        _NoPredictor,
        collection_spec,
        plan_trials,
        recorded_trial,
    )
    from slipguard.sensor.factory import sensor_core
    from slipguard.stack.runner import run_loop

    config = CollectConfig(objects=["box"], target_pdc=[50.0], repetitions=1,
                           procedures=["slip"], labels="tangential")  # fmt: skip
    (spec,) = plan_trials(config, seed=0)
    tspec = collection_spec(spec, 0, config)
    arm = arm_core(tspec)
    try:
        trace = run_loop(arm, sensor_core(tspec), _NoPredictor(), controller_core(tspec),
                         tspec.max_frames)  # fmt: skip
    finally:
        arm.close()
    trial = recorded_trial(spec, 0, config, tspec, trace, contacts=None)
    assert trial.meta["source"] == "rig" and trial.meta["reached_target"]
    assert np.isnan(trial.slip_speed).all() and np.isnan(trial.normal_force).all()
    assert (trial.label == 1).sum() > 10  # the survey moved in the contact plane
    sliding = msgspec.structs.replace(config, labels="sliding")
    with pytest.raises(DatasetError, match="sliding labels need the simulator's sliding speed"):
        recorded_trial(spec, 0, sliding, tspec, trace, contacts=None)
    with pytest.raises(DatasetError, match="have no arm state"):
        short = type(trace)(frames=trace.frames, arm=trace.arm[:-1], commands=trace.commands)
        recorded_trial(spec, 0, config, tspec, short, contacts=None)


@pytest.mark.parametrize(
    "physics", [HERTZ_NO_LAG, SOFT_LAGGED], ids=["hertz-no-lag", "soft-lagged"]
)
def test_the_finger_comes_straight_down_and_does_not_slide_as_it_touches(physics):
    """§3.2: the finger is lowered toward the object until contact. Steered by the electrodes'
    rest noise it came down 8-11 mm/s sideways, and on the soft, lagged rig the skin slid for
    3-4 frames as it touched: the first 'slip' of 4 of 6 static trials of a quick collection."""
    from slipguard.config.files import QUICK_COLLECT
    from slipguard.constants import FRAME_DT, P_THRESH_COUNTS, X_PDC

    config = msgspec.structs.replace(QUICK_COLLECT, physics=physics)
    for spec in [s for s in plan_trials(config, 0) if s.procedure == "static"][:3]:
        t = collect_trial(spec, 0, config)
        touch = int(np.argmax(t.tared()[:, X_PDC] >= P_THRESH_COUNTS))
        v = np.diff(t.tip_position[: touch - 1], axis=0) / FRAME_DT
        assert np.abs(v[:, :2]).max() < 1e-4 and v[-1, 2] < -0.0025  # down, not sideways
        assert not (t.label[touch : touch + 10] == LABEL_SLIP).any()


def test_the_pressure_loop_holds_light_and_firm_targets_on_a_lagged_arm():
    """With a 50 ms servo lag the unscaled loop overshot a 20-count target 1.9x and a 150-count
    one 2x, and settled 2 of 6 static trials at 150 (issue 12 notes); designed for the lag and
    with a guarded approach, it reaches each target within its band, overshooting < 1.5x."""
    from slipguard.config.files import QUICK_COLLECT
    from slipguard.constants import P_THRESH_COUNTS, X_PDC

    config = msgspec.structs.replace(QUICK_COLLECT, physics=SOFT_LAGGED, target_pdc=[20.0, 150.0])
    static = [s for s in plan_trials(config, 0) if s.procedure == "static"]
    for target in (20.0, 150.0):
        for spec in [s for s in static if s.target_pdc == target][:2]:
            t = collect_trial(spec, 0, config)
            pdc = t.tared()[:, X_PDC]
            touch = int(np.argmax(pdc >= P_THRESH_COUNTS))
            assert t.meta["reached_target"], (spec.object, target)
            assert pdc[touch : touch + 60].max() < 1.5 * target, (spec.object, target)


def test_the_rigs_pdc_law_reaches_the_sensor_of_a_collection():
    """physics.pdc_law picks the sensor's Pdc map for every trial of a collection: on the FE
    fluid-pressure map (fewer counts per newton) a 150-count static target is held at a larger
    force than on the tanh map, and each target is still reached."""
    from slipguard.config.files import QUICK_COLLECT
    from slipguard.constants import X_PDC

    hold = {}
    for law in ("tanh", "biotac-fem"):
        physics = msgspec.structs.replace(SOFT_LAGGED, pdc_law=law)
        config = msgspec.structs.replace(QUICK_COLLECT, physics=physics, target_pdc=[150.0])
        spec = next(s for s in plan_trials(config, 0) if s.procedure == "static")
        t = collect_trial(spec, 0, config)
        assert t.meta["reached_target"], law
        held = np.abs(t.tared()[:, X_PDC] - 150.0) < 0.25 * 150.0
        hold[law] = float(np.median(t.normal_force[held]))
    assert hold["biotac-fem"] > 1.2 * hold["tanh"], hold


def test_the_survey_speed_is_drawn_within_the_configured_range():
    """The realism collections slide at their real source's speed (Penn 1 cm/s)."""
    from slipguard.config.files import REALISM_COLLECTS
    from slipguard.constants import SURVEY_SPEED_MAX
    from slipguard.experiments.collect import collection_spec

    config = CollectConfig(
        objects=["box", "ball"],
        target_pdc=[50.0],
        repetitions=4,
        procedures=["slip"],
        survey_speed_min=0.02,
        survey_speed_max=0.03,
    )
    speeds = [
        collection_spec(s, 0, config).collection.survey_speed for s in plan_trials(config, seed=0)
    ]
    assert len(speeds) == 8 and all(0.02 <= v <= 0.03 for v in speeds) and np.ptp(speeds) > 0
    penn = REALISM_COLLECTS["penn-haptics"]
    assert {collection_spec(s, 0, penn).collection.survey_speed for s in plan_trials(penn, seed=0)
            if s.procedure == "slip"} == {0.01}  # fmt: skip
    wide = [collection_spec(s, 0, CollectConfig()).collection.survey_speed
            for s in plan_trials(CollectConfig(), seed=0)[:40]]  # fmt: skip
    assert max(wide) <= SURVEY_SPEED_MAX and max(wide) > 0.03  # the default range: 0.01-0.05
    with pytest.raises(ValueError, match="survey_speed_min 0.04 exceeds survey_speed_max 0.02"):
        CollectConfig(survey_speed_min=0.04, survey_speed_max=0.02)


def test_a_slip_trial_slides_for_the_configured_time():
    """`survey_s` reaches the controller: a slip trial slides for it (the realism collections
    slide their sources' 5 s, the training collection §3.2's short stroke), a static trial
    still holds for STATIC_HOLD_S, and a dataset written before the key resumes at its 0.8 s."""
    from slipguard.constants import STATIC_HOLD_S, SURVEY_S, SURVEY_S_MAX
    from slipguard.messages import decode_stored

    def survey_frames(config: CollectConfig, procedure: str) -> int:
        spec = next(s for s in plan_trials(config, 0) if s.procedure == procedure)
        return collect_trial(spec, 0, config).meta["survey_frames"]

    base = CollectConfig(objects=["box"], target_pdc=[150.0], repetitions=1,
                         survey_speed_min=0.01, survey_speed_max=0.01)  # fmt: skip
    longer = msgspec.structs.replace(base, survey_s=2.0)
    assert abs(survey_frames(base, "slip") - SURVEY_S * FRAME_HZ) <= 1
    assert abs(survey_frames(longer, "slip") - 2.0 * FRAME_HZ) <= 1
    assert abs(survey_frames(longer, "static") - STATIC_HOLD_S * FRAME_HZ) <= 1
    old = {k: v for k, v in msgspec.to_builtins(base).items() if k != "survey_s"}
    assert decode_stored(old, CollectConfig) == base  # an older manifest's config
    with pytest.raises(msgspec.ValidationError, match="survey_s"):
        msgspec.convert({"survey_s": SURVEY_S_MAX + 1}, CollectConfig)


def test_the_designed_pressure_loop_keeps_more_of_a_slide_in_its_band():
    """The electrodes' normal is degrees off the surface, so a slide leaks into the normal.
    On the same trials of the default rig, the PI loop of survey.py keeps more survey frames
    within +-50% of the target than eq. (10)'s lag-scaled PD loop (its gains before issue 12's
    change; 38% against 63% of frames over a 210-trial collection)."""
    import dataclasses

    from slipguard.arm.factory import arm_core
    from slipguard.constants import X_PDC
    from slipguard.controller.procedures import CollectionCore, CollectionProcedure
    from slipguard.controller.survey import SurveyGains
    from slipguard.experiments.collect import _NoPredictor, collection_spec
    from slipguard.sensor.factory import sensor_core
    from slipguard.stack.runner import run_loop

    config = CollectConfig(objects=["box", "tape", "cup"], target_pdc=[20.0, 50.0],
                           procedures=["slip"], repetitions=2)  # fmt: skip
    within = {"pi": [], "pd": []}
    for spec in plan_trials(config, 7):
        tspec = collection_spec(spec, 7, config)
        for loop in within:
            core = CollectionCore(tspec.collection, tspec.physics)
            if loop == "pd":
                plan = core.procedure.plan
                old = SurveyGains().for_servo_lag(tspec.physics.servo_lag_s)
                core.procedure = CollectionProcedure(dataclasses.replace(plan, gains=old))
            arm = arm_core(tspec)
            try:
                sensor = sensor_core(tspec, sensor_seed=7)
                trace = run_loop(arm, sensor, _NoPredictor(), core, tspec.max_frames)
            finally:
                arm.close()
            pdc = np.array([f.vector()[X_PDC] for f in trace.frames])
            pdc -= pdc[:20].mean()
            survey = [c.seq for c in trace.commands if c.mode == "survey"]
            within[loop].extend(np.abs(pdc[survey] - spec.target_pdc) < 0.5 * spec.target_pdc)
    assert len(within["pi"]) > 500 and len(within["pd"]) > 500
    assert np.mean(within["pi"]) > np.mean(within["pd"]) + 0.1, {
        k: float(np.mean(v)) for k, v in within.items()
    }


def test_the_summary_says_how_the_pressure_loop_held_the_surveys(dataset):
    """Each trial counts its survey frames within +-50% of the target and out of contact; the
    summary adds them up per procedure and the table gives the shares. A static hold, where the
    arm stands still at its target, stays within the band."""
    from slipguard.data.summary import summary_table

    manifest = json.loads((dataset / "manifest.json").read_text())
    for procedure in ("slip", "static"):
        entries = [e for e in manifest["trials"] if e["procedure"] == procedure]
        s = manifest["summary"][procedure]
        for key in ("frames", "in_band", "no_contact"):
            assert s[f"survey_{key}"] == sum(e["survey"][key] for e in entries)
        assert s["survey_in_band"] + s["survey_no_contact"] <= s["survey_frames"]
        assert s["survey_frames"] > 0
    static = manifest["summary"]["static"]
    assert static["survey_in_band"] / static["survey_frames"] > 0.9
    assert static["survey_no_contact"] == 0
    table = summary_table(manifest)
    share = 100 * static["survey_in_band"] / static["survey_frames"]
    assert f"| {share:.0f}% | 0% |" in table


def test_survey_contact_counts_the_survey_frames_by_their_tared_pdc(dataset):
    """survey_contact against a hand count on a stored trial's tared Pdc with a chosen mask."""
    from slipguard.constants import X_PDC
    from slipguard.experiments.collect import survey_contact

    trial = next(t for t in load_dataset(dataset) if t.meta["procedure"] == "slip")
    pdc = trial.tared()[:, X_PDC]
    survey = np.ones(trial.n_frames, dtype=bool)
    survey[::3] = False  # every frame but each third: the rest (out of contact) and the slide
    target, p_thresh = trial.meta["target_pdc"], trial.meta["thresholds"]["p_thresh"]
    want_in = sum(abs(p - target) < 0.5 * target and p >= p_thresh for p in pdc[survey])
    want_out = sum(p < p_thresh for p in pdc[survey])
    assert survey_contact(trial, survey.tolist()) == {
        "survey_frames": int(survey.sum()),
        "survey_in_band": want_in,
        "survey_no_contact": want_out,
    }
    assert want_out > 0 and want_in > 0  # the mask spans both
    trial.meta = dict(trial.meta, target_pdc=10.0)  # a band (5-15) reaching below contact (8)
    between = sum(5.0 < p < p_thresh for p in pdc[survey])  # in the band, out of contact
    light = sum(abs(p - 10.0) < 5.0 for p in pdc[survey]) - between
    assert between > 0  # the approach and the retreat pass through 5-8 counts
    assert survey_contact(trial, survey.tolist())["survey_in_band"] == light
