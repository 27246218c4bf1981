"""`slipguard report`: one Markdown report of the campaigns next to the paper's findings.

Reads the stored campaigns (`slipguard experiment plane|partner|window`), re-makes their tables
and figures, and checks each finding of the paper (§4.5, §4.6) against our numbers, saying
plainly whether they agree.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

from slipguard.constants import FRAME_HZ, SENSOR_MODEL, SLIP_SPEED_THRESH_M_S, TRIAL_MAX_S
from slipguard.errors import UserError
from slipguard.experiments.offline_lead import plane_offline_section
from slipguard.experiments.store import ResultStore
from slipguard.markdown import md_table
from slipguard.messages import RigPhysics, decode_stored
from slipguard.sensor.params import BioTacParams
from slipguard.skin_mechanics import TIP_LAWS

# §4.5: Kruskal-Wallis p-values across horizons, per feature (the paper's numbers)
PAPER_KRUSKAL_P = {
    "spectral": 0.9563, "single": 0.1386, "delta": 0.04688, "complex": 0.0029,
    "complex_delta": 0.0091,
}  # fmt: skip
ALPHA = 0.05


def verdict(ok: bool | None) -> str:
    """'agrees', 'does not agree', or n/a when our number is missing."""
    return "n/a (not enough data)" if ok is None else ("agrees" if ok else "does not agree")


def plane_findings(rows: list[dict]) -> list[tuple[str, str, str]]:
    """(paper's finding, our number, verdict) for §4.5."""
    from slipguard.experiments import stats as st

    summary = st.mean_std_over_objects(st.success_rates(rows))
    kw = st.kruskal_by_feature(rows)
    feats = st.feature_order({f for f, _ in summary})
    learned = [f for f in feats if f != "spectral"]

    def mean(f: str, taus) -> float:
        vals = [summary[(f, t)].mean for t in taus if (f, t) in summary]
        return float(np.mean(vals)) if vals else float("nan")

    taus = sorted({t for _, t in summary})
    low, high = [t for t in taus if t < 10], [t for t in taus if t >= 10]
    out = []
    if low and high and learned:
        diffs = {f: mean(f, high) - mean(f, low) for f in learned}
        text = ", ".join(f"{f} {d * 100:+.0f} points" for f, d in diffs.items())
        known = [d for d in diffs.values() if d == d]
        out.append(("Success rises with tau_f, above all for tau_f >= 10, for every learned "
                    "feature (Fig. 11, 13)", f"mean success tau>=10 minus tau<10: {text}",
                    verdict(all(d > 0 for d in known) if known else None)))  # fmt: skip
    if "spectral" in kw:
        p = kw["spectral"].p
        out.append(("The spectral classifier is unaffected by tau_f (KW p = 0.9563)",
                    f"KW p = {p:.3g}", verdict(None if p != p else p > ALPHA)))  # fmt: skip
    if "spectral" in feats and high and learned:
        spec = mean("spectral", high)
        best = max(learned, key=lambda f: mean(f, high))
        out.append(("For tau_f >= 10 the predictors match or beat the spectral classifier",
                    f"best learned ({best}) {mean(best, high):.0%} vs spectral {spec:.0%}",
                    verdict(mean(best, high) >= spec)))  # fmt: skip
    for f in learned:
        if f in kw and f in PAPER_KRUSKAL_P:
            ours, theirs = kw[f].p, PAPER_KRUSKAL_P[f]
            same = None if ours != ours else (ours < ALPHA) == (theirs < ALPHA)
            out.append((f"KW across horizons for {f}: p = {theirs:g} "
                        f"({'significant' if theirs < ALPHA else 'not significant'})",
                        f"p = {ours:.3g}", verdict(same)))  # fmt: skip
    return out


def partner_findings(rows: list[dict]) -> list[tuple[str, str, str]]:
    """(paper's finding, our number, verdict) for §4.6."""
    from slipguard.experiments import stats as st

    out = []
    spectral = [r for r in rows if r["feature"] == "spectral"]
    learned = [r for r in rows if r["feature"] != "spectral"]
    if spectral and learned:
        ds, dl = st.drop_rate(spectral), st.drop_rate(learned)
        out.append(("The spectral controller fails with the partner; the predictors succeed",
                    f"drop rate spectral {ds:.0%}, learned {dl:.0%}",
                    verdict(ds > dl)))  # fmt: skip
    pairs = [(r["tau"], r["reaction_s"]) for r in learned if r.get("reaction_s") is not None]
    if len({t for t, _ in pairs}) >= 2:
        t, v = np.array(pairs, float).T
        slope = float(np.polyfit(t, v, 1)[0])
        out.append(("Larger tau_f shortens the response to the partner's moves",
                    f"reaction time vs tau_f: {slope * 1e3 * 10:+.1f} ms per 10 frames",
                    verdict(slope < 0)))  # fmt: skip
    return out


def closed_loop(store: ResultStore, rows: list[dict]) -> list[dict]:
    """Per trial: feature, tau, object, held, exit timing (`stats.exit_timing`), the followed
    model's slip bursts from its first slip said in the exit on, whether stabilizing ran for the
    campaign's whole trial_max_s, whether the exit pushed toward the plane (its component away
    from the wall < 0), and whether slip was already said on the pinned, still object: on the
    frame the exit began (`alarmed`) and over the settle (`settle_said`); where eq. (11)
    pushed (`press_angles`) and how its N was taken (the campaign's `press_normal`)."""
    import json

    from slipguard.experiments import stats as st
    from slipguard.trials import WALL_EXIT

    settings = store.root / "campaign.json"
    stored = json.loads(settings.read_text()) if settings.exists() else {}
    max_s = stored.get("trial_max_s")
    full = round(FRAME_HZ * (max_s or TRIAL_MAX_S))
    out = []
    for r in rows:
        trace = store.trace(r["trial"])
        modes = trace["mode"].astype(str)
        timing = st.exit_timing(modes, r.get("slide_onset", -1))
        stabilizing = np.flatnonzero(modes == "stabilize")
        first = stabilizing[0] if len(stabilizing) else len(modes)
        exits = np.flatnonzero(modes == "exit")
        slip = trace["slip"].astype(bool)
        said = slip[first:]
        pinned = np.flatnonzero(modes == "settle")
        # the exit's first frame; in stores made before it always moved, a trial that said slip
        # as the settle ended went straight to its first stabilize frame
        began = exits[0] if len(exits) else first if len(stabilizing) else None
        exit_v = r.get("exit_velocity")
        out.append({
            "feature": r["feature"], "tau": r["tau"], "object": r["object"],
            "held": not r["dropped"], "response": timing.response, "lead": timing.lead,
            "slid": r.get("slide_onset", -1) >= 0,
            "bursts": st.slip_bursts(said),
            "burst_slid": st.bursts_sliding(said, trace["sliding"][first:])
            if "sliding" in trace else [(math.nan, math.nan)] * len(st.slip_bursts(said)),
            "full_length": len(stabilizing) >= full,
            "toward": None if exit_v is None else float(np.dot(exit_v, WALL_EXIT)) < 0,
            "pinned": r.get("pinned_force"),
            "exited": bool(len(exits)),
            "pdc_exit": float(trace["pdc"][exits[0] - 1]) if len(exits) and exits[0] else None,
            "said_share": float(said.mean()) if len(said) else None,
            "alarmed": began is not None and bool(slip[began]),
            "settle_said": float(slip[pinned].mean()) if len(pinned) else None,
            **press_angles(trace, modes),
            "press_normal": stored.get("press_normal", "live"),
        })  # fmt: skip
    return out


def _angle_deg(vectors: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angles (degrees) of the finite, non-zero rows of `vectors` from the unit `axis`."""
    v = vectors[np.isfinite(vectors).all(axis=1)]
    norm = np.linalg.norm(v, axis=1)
    v, norm = v[norm > 0], norm[norm > 0]
    return np.degrees(np.arccos(np.clip(v @ axis / norm, -1.0, 1.0)))


def press_angles(trace: dict, modes: np.ndarray) -> dict[str, float | None]:
    """Median angle from the wall's true normal (into the wall) of eq. (11)'s command while
    stabilizing (`press_deg`), and of the electrodes' normal estimate on the pinned, still
    contact (`still_deg`); None where the trace holds no such frames (or no cmd / normal)."""
    from slipguard.trials import WALL_EXIT

    into = -WALL_EXIT
    out: dict[str, float | None] = {"press_deg": None, "still_deg": None}
    for key, name, mode in (("press_deg", "cmd", "stabilize"), ("still_deg", "normal", "settle")):
        if name in trace and len(a := _angle_deg(trace[name][modes == mode], into)):
            out[key] = float(np.median(a))
    return out


def press_check(cells: list[dict]) -> tuple[str, str, str] | None:
    """How far off the wall's normal eq. (11) pushes, with N estimated from the electrodes."""
    press = [c["press_deg"] for c in cells if c.get("press_deg") is not None]
    still = [c["still_deg"] for c in cells if c.get("still_deg") is not None]
    if not press:
        return None
    p10, p50, p90 = np.percentile(press, [10, 50, 90])
    measured = (
        f"median {p50:.0f} deg [p10 {p10:.0f}, p90 {p90:.0f}] over {len(press)} trials "
        f"(cos {np.cos(np.radians(p50)):.2f} of delta into the wall)"
    )
    for name, held in (("held", True), ("dropped", False)):
        if got := [c["press_deg"] for c in cells
                   if c.get("press_deg") is not None and c["held"] == held]:  # fmt: skip
            measured += f"; {name} {np.median(got):.0f} deg ({len(got)})"
    if still:
        measured += f"; the estimate on the pinned, still contact: {np.median(still):.0f} deg"
    how = {c.get("press_normal", "live") for c in cells}
    n_from = (
        "re-estimated every frame"
        if how == {"live"}
        else "held from the exit's start"
        if how == {"exit"}
        else "live and held trials mixed"
    )
    return ("(where eq. (11) pushes) the command's angle from the wall's normal while "
            f"stabilizing (N from the electrodes, {n_from}), per trial's median",
            measured,
            "measured")  # fmt: skip


def _quartiles(values: list) -> str:
    got = [v for v in values if v is not None]
    if not got:
        return "-"
    q1, med, q3 = np.percentile(got, [25, 50, 75])
    return f"{med:+.0f} [{q1:+.0f}, {q3:+.0f}]"


def timing_md(cells: list[dict]) -> str:
    """Closed-loop timing per (feature, tau_f): frames from the exit to the first slip said,
    the lead of that response on the skin's first sliding, and the held share."""
    keys = sorted({(c["feature"], c["tau"]) for c in cells})
    body = []
    for f, t in keys:
        cs = [c for c in cells if (c["feature"], c["tau"]) == (f, t)]
        said = [c for c in cs if c["response"] is not None]
        body.append([f, t, len(cs), len(said), _quartiles([c["response"] for c in cs]),
                     _quartiles([c["lead"] for c in cs]), sum(c["slid"] for c in cs),
                     f"{sum(c['held'] for c in cs)}/{len(cs)}"])  # fmt: skip
    return md_table(["feature", "tau_f", "trials", "slip said in the exit",
                     "exit to slip said (frames, median [q1, q3])",
                     "lead on sliding (frames; + before the skin slid)", "skin slid", "held"],
                    body)  # fmt: skip


CHECK_DELAY_OBJECTS = ("box", "cup", "watering_can")


def plane_checks(rows: list[dict], cells: list[dict]) -> list[tuple[str, str, str]]:
    """The falsifiable checks of issue 13 on the plane campaign (checks, not targets)."""
    out = []
    for obj in CHECK_DELAY_OBJECTS:
        said = [c for c in cells
                if c["object"] == obj and c["tau"] == 0 and c["response"] is not None]  # fmt: skip
        d = [c["response"] for c in said]
        quiet = [c["response"] for c in said if not c.get("alarmed")]
        med = float(np.median(d)) if d else math.nan
        out.append((f"detectors' (tau_f 0) median delay after the exit >= 2 frames: {obj}",
                    (f"{med:g} frames (n = {len(d)}); quiet as the exit began: "
                     + (f"{np.median(quiet):g} frames (n = {len(quiet)})" if quiet else "none"))
                    if d else "no response",
                    verdict(None if not d else med >= 2)))  # fmt: skip
    never = [c for c in cells if not c["exited"]]
    per_object = sorted(Counter(c["object"] for c in never).items())
    out.append(("every plane trial runs its exit (in stores made before the exit's first "
                "frame always moved, a slip said as the settle ended skipped the exit, and "
                "nothing could drop)",
                f"{len(never)}/{len(cells)} never exited"
                + (f" ({', '.join(f'{o} {n}' for o, n in per_object)}), "
                   f"{sum(c['held'] for c in never)} of them counted as held" if never else ""),
                verdict(not never)))  # fmt: skip
    out.append(alarm_check(cells))
    capped = sum(c["full_length"] for c in cells)
    out.append(("fewer than 10% of plane trials stabilize for the full trial_max_s (10 s)",
                f"{capped}/{len(cells)} ({100 * capped / len(cells):.0f}%)",
                verdict(capped < 0.1 * len(cells))))  # fmt: skip
    spectral = [b for c in cells if c["feature"] == "spectral" for b in c["bursts"]]
    if spectral:
        p90 = float(np.percentile(spectral, 90))
        out.append(("after its first detection the spectral classifier says slip in bursts "
                    "of at most ~2 frames (Fig. 8)",
                    f"burst length median {np.median(spectral):g}, 90th percentile {p90:g} "
                    f"frames ({len(spectral)} bursts)", verdict(p90 <= 3)))  # fmt: skip
        out.append(burst_sliding_check(cells))
    toward = [c for c in cells if c["toward"]]
    if toward:
        out.append(("(what a sample toward the plane does) an exit whose normal component "
                    "points into the wall presses the object instead of releasing it",
                    f"{len(toward)}/{len(cells)} trials; held {sum(c['held'] for c in toward)}"
                    f", slip said in {sum(c['response'] is not None for c in toward)}",
                    "measured"))  # fmt: skip
    if row := press_check(cells):
        out.append(row)
    return out


LONG_BURST_FRAMES = 5  # a spectral burst this long is no Fig. 8 flicker


def _burst_slid(cell: dict) -> list[tuple[float, float]]:
    return cell.get("burst_slid") or [(math.nan, math.nan)] * len(cell["bursts"])


def burst_sliding_check(cells: list[dict]) -> tuple[str, str, str]:
    """What the skin did while the spectral classifier said slip, in long and in short bursts:
    the median over bursts of each burst's median true sliding speed, and the share of burst
    frames sliding by the label's rule (a measurement that explains the burst check; the
    simulation's truth, absent from stores recorded before it was traced)."""
    pairs = [(n, speed, share) for c in cells if c["feature"] == "spectral"
             for n, (speed, share) in zip(c["bursts"], _burst_slid(c), strict=True)
             if math.isfinite(speed)]  # fmt: skip
    name = (
        f"(why the bursts are long) what the skin does over the object in the spectral "
        f"classifier's bursts of >= {LONG_BURST_FRAMES} frames and in its short ones"
    )
    if not pairs:
        return name, "the store's traces carry no sliding speed", "n/a"
    text = []
    for label, keep in (("long", lambda n: n >= LONG_BURST_FRAMES),
                        ("short", lambda n: n < LONG_BURST_FRAMES)):  # fmt: skip
        group = [(n, v, f) for n, v, f in pairs if keep(n)]
        frames = sum(n for n, _, _ in group)
        if not frames:
            text.append(f"{label}: none")
            continue
        speed = 1e3 * float(np.median([v for _, v, _ in group]))
        slid = sum(n * f for n, _, f in group) / frames
        text.append(
            f"{label} ({len(group)} bursts): {speed:.2g} mm/s, {100 * slid:.0f}% of "
            f"{frames} frames above the label's {1e3 * SLIP_SPEED_THRESH_M_S:g} mm/s"
        )
    return name, "; ".join(text), "measured"


def alarm_check(cells: list[dict]) -> tuple[str, str, str]:
    """How often the model already said slip on the pinned object: on the frame its exit began
    (still saying it on the next, it stabilizes one frame into the exit, whatever the exit
    does) and over the settle (the mean of the trials' shares). A measurement: the paper
    reports no alarms at the pin."""
    alarmed = [c for c in cells if c.get("alarmed")]
    per_object = sorted(Counter(c["object"] for c in alarmed).items())
    settle = [c["settle_said"] for c in cells if c.get("settle_said") is not None]
    return ("slip said on the pinned object before the exit (the object is still, or creeps "
            "at the pin)",
            f"{len(alarmed)}/{len(cells)} trials said slip as the exit began"
            + (f" ({', '.join(f'{o} {n}' for o, n in per_object)}; "
               f"{sum(c['held'] for c in alarmed)} held)" if alarmed else "")
            + (f"; slip said on a mean {np.mean(settle):.0%} of a trial's settle frames"
               if settle else ""),
            "measured")  # fmt: skip


def full_length_md(cells: list[dict], ceiling: float | None) -> str:
    """Which trials stabilize for the whole trial: per object, the pinning force, the tared
    Pdc the frame before the exit against the Pdc ceiling (None: a map without one), the trials
    that ran to the end and the share of frames the model said slip from its first press on
    (medians)."""

    def med(values: list) -> str:
        got = [v for v in values if v is not None]
        return f"{np.median(got):.2f}" if got else "-"

    rows = []
    for obj in sorted({c["object"] for c in cells}):
        cs = [c for c in cells if c["object"] == obj]
        rows.append([obj, med([c["pinned"] for c in cs]), med([c["pdc_exit"] for c in cs]),
                     f"{sum(c['full_length'] for c in cs)}/{len(cs)}",
                     med([c["said_share"] for c in cs if c["full_length"]])])  # fmt: skip
    top = math.inf if ceiling is None else 0.95 * ceiling
    near = [c for c in cells if c["pdc_exit"] is not None and c["pdc_exit"] >= top]
    rest = [c for c in cells if c["pdc_exit"] is not None and c["pdc_exit"] < top]

    def said(cs: list[dict]) -> str:
        got = [c["said_share"] for c in cs if c["said_share"] is not None]
        return f"{np.median(got):.0%}" if got else "-"

    def share(cs: list[dict]) -> str:
        n = sum(c["full_length"] for c in cs)
        return f"{n}/{len(cs)} ({100 * n / len(cs):.0f}%)" if cs else "none"

    split = (
        f"\n\nWith tared Pdc within 5% of the sensor's ceiling ({ceiling:g} counts) before the "
        f"exit, {share(near)} trials ran the whole trial; below it, {share(rest)}. Near the "
        "ceiling Pdc no longer follows the force; there the models said slip on a median "
        f"{said(near)} of the frames after their first press ({said(rest)} below it)."
        if ceiling is not None
        else "\n\nThe sensor's Pdc map has no ceiling below the ADC's (the FE fluid pressure); "
        f"{share(rest)} trials ran the whole trial; over all trials the models said slip on "
        f"a median {said(rest)} of the frames after their first press."
    )
    return (
        "### plane: which trials stabilize for the whole trial\n\n"
        + md_table(
            [
                "object",
                "pinning force (N)",
                "tared Pdc before the exit",
                "ran the whole trial",
                "slip said after the first press (share, those)",
            ],
            rows,
        )  # fmt: skip
        + split
    )


def quiet_success_md(cells: list[dict]) -> str:
    """Success counted over the trials whose model was quiet as the exit began (the mean over
    objects of the held share): a model already saying slip on the pinned object stabilizes
    one frame into the exit whatever the exit does if it keeps saying so, so counting it as
    held flatters it."""
    taus = sorted({c["tau"] for c in cells})
    body = []
    for f in sorted({c["feature"] for c in cells}):
        row: list = [f]
        for t in taus:
            cs = [c for c in cells if (c["feature"], c["tau"]) == (f, t)]
            quiet = [c for c in cs if c["exited"] and not c["alarmed"]]
            shares = [np.mean([c["held"] for c in quiet if c["object"] == o])
                      for o in sorted({c["object"] for c in quiet})]  # fmt: skip
            row.append(f"{100 * np.mean(shares):.0f} ({len(cs) - len(quiet)})" if shares else "-")
        body.append(row)
    return (
        "### plane: success over the trials whose model was quiet as the exit began\n\n"
        "Mean over objects of the held share (%), counting only trials whose exit ran with no "
        "slip said on its first frame; in brackets the trials left out (slip already said on "
        "the pinned object), which the tables above count as they ended.\n\n"
        + md_table(["feature", *(f"tau_f = {t}" for t in taus)], body)
    )


def exit_delays(cells: list[dict]) -> dict[tuple[str, int], list[int]]:
    """Per (feature, tau_f): frames from the exit's start to the first slip said (the
    controller's first stabilize frame; `closed_loop`'s response), over the trials that reached
    it with their model quiet on the exit's first frame: a model already saying slip at the pin
    is no reaction to it."""
    delays: dict[tuple[str, int], list[int]] = {}
    for c in cells:
        if c["response"] is not None and not c["alarmed"]:
            delays.setdefault((c["feature"], c["tau"]), []).append(c["response"])
    return delays


def median_delay(delays: dict[tuple[str, int], list[int]]) -> float:
    """The median over every cell's trials (NaN without any)."""
    return float(np.median(np.concatenate(list(delays.values())))) if delays else math.nan


def rig_words(physics: RigPhysics) -> tuple[str, str]:
    """How the campaign's rig lets the exit start, and the contact it leaves (plane_why)."""
    law = TIP_LAWS[physics.tip_law]
    tip = (f"the {physics.tip_law} tip, secant {law.secant(0.1) / 1e3:.1f}-"
           f"{law.secant(5.0) / 1e3:.1f} kN/m over 0.1-5 N")  # fmt: skip
    if physics.servo_lag_s > 0:
        start = (f"a random velocity the arm reaches with its {1e3 * physics.servo_lag_s:g} ms "
                 "servo lag")  # fmt: skip
    else:
        start = "a random step of the arm's velocity"
    return start, tip


def plane_why(rows: list[dict], delays: dict[tuple[str, int], list[int]],
              physics: RigPhysics | None = None) -> str:  # fmt: skip
    """Numbers that explain the plane results: how soon after the exit slip is first said,
    and how trials end (a reaction of a frame or two leaves tau_f nothing to add)."""
    start, tip = rig_words(physics or RigPhysics())
    table = md_table(
        ["feature", "tau_f", "frames from the exit to the first slip said (median)", "trials"],
        ((f, t, f"{np.median(d):.0f}", len(d)) for (f, t), d in sorted(delays.items())),
    )
    overall = median_delay(delays)
    ends: dict[str, int] = {}
    for r in rows:
        ends[r["end"].split(":")[0]] = ends.get(r["end"].split(":")[0], 0) + 1
    capped = sum(r["frames"] >= FRAME_HZ * TRIAL_MAX_S for r in rows)
    return (
        "### plane: why, where we can tell\n\n"
        f"The exit is {start}: nothing in the frames before it "
        "announces it, so no horizon can see it coming. Once it starts, the pad comes off a "
        f"contact ({tip}, in series with the object) and "
        "the signal changes: over all cells the models say slip a median "
        f"{overall:g} frame(s) into the exit (1 is the least a reaction can take; per cell "
        "below). A longer horizon could only pay if the models reacted later than the object "
        "can afford: the reaction window (next section, when measured) shows how late that "
        "is per object.\n\n"
        + table
        + f"\n\nHow trials ended: {ends}; {capped} of {len(rows)} ran for 10 s or more of "
        "frames, the settle and the exit included (slip said again within every 2 s while the "
        "controller pressed; the falsifiable checks below count the stabilizing frames alone)."
    )


def horizon_delays(delays: dict[tuple[str, int], list[int]]) -> dict[int, float]:
    """Per tau_f: the learned models' (not the spectral classifier's) median frames from the
    exit to the first slip said."""
    taus = sorted({t for f, t in delays if f != "spectral"})
    return {t: float(np.median(np.concatenate([d for (f, u), d in delays.items()
                                               if u == t and f != "spectral"])))
            for t in taus}  # fmt: skip


def window_why(window: Path, plane_rows: list[dict], model_delay: float,
               plane_physics: RigPhysics | None = None,
               per_horizon: dict[int, float] | None = None) -> str:  # fmt: skip
    """The reaction-window trials (`slipguard experiment window`) next to the campaign: the
    success a sustained response reaches per reaction delay, and how soon the models react
    (`per_horizon`: per tau_f, `horizon_delays`); flagged when the two ran on different rig
    physics (their windows would not apply)."""
    from slipguard.experiments.window import WindowCampaign, window_table, window_table_md

    rows = ResultStore(window, readonly=True).rows()
    if not rows:
        return f"### plane: reaction window\n\nNo window trials stored in {window}."
    rig = stored_physics(window, WindowCampaign)
    plane = plane_physics or RigPhysics()
    other = (
        f"**These window trials ran on another rig ({rig_name(rig)}) than the campaign "
        f"({rig_name(plane)}): their windows do not apply to its trials.**\n\n"
        if rig != plane
        else ""
    )
    table = window_table(rows)

    def held(d: int) -> str:
        h, n = (
            sum(table[k][0] for k in table if k[1] == d),
            sum(table[k][1] for k in table if k[1] == d),
        )
        return f"{h}/{n} ({100 * h / n:.0f} %) at d = {d}"

    delays = sorted({d for _, d in table})
    ours = sum(not r["dropped"] for r in plane_rows)
    reaction = f"reacting a median {model_delay:g} frame(s) into the exit"
    if per_horizon:
        reaction += (
            ". Per horizon the learned models react a median "
            + ", ".join(f"{d:g} (tau_f {t})" for t, d in sorted(per_horizon.items()))
            + " frames into the exit"
        )
    return (
        "### plane: reaction window (how late may the controller react?)\n\n"
        + other
        + "`slipguard experiment window`: the campaign's exits and seeds with a scripted trigger "
        "in place of a model: eq. (11) starts d frames into the exit and stays on (d = 1: the "
        "second exit frame says slip, as the models do). Held / trials:\n\n"
        + window_table_md(rows)
        + f"\n\nA sustained response holds {'; '.join(held(d) for d in delays[:3])}; the "
        f"campaign's models held {ours}/{len(plane_rows)} "
        f"({100 * ours / len(plane_rows):.0f} %), {reaction}, "
        f"{_window_verdict(held, delays, model_delay, per_horizon)}."
    )


def _window_verdict(held: Callable[[int], str], delays: list[int], model_delay: float,
                    per_horizon: dict[int, float] | None) -> str:  # fmt: skip
    """Whether a longer horizon can pay: it does when the detectors (the shortest horizon)
    react later than the longest horizon, inside the window's delays."""
    if per_horizon:
        first, last = per_horizon[min(per_horizon)], per_horizon[max(per_horizon)]
        if first > delays[0] and last < first and {round(first), round(last)} <= set(delays):
            return (
                f"so here a longer horizon pays: the detectors react {first:g} frames in, where "
                f"a sustained response holds {held(round(first))}, the tau_f {max(per_horizon)} "
                f"models {last:g}, where it holds {held(round(last))}"
            )
        if first > delays[0]:
            return (f"so the detectors react {first:g} frames in, later than the earliest "
                    "reaction, and a longer horizon reacts no earlier")  # fmt: skip
    if model_delay <= delays[0]:
        return ("so no model reacts later than the earliest possible reaction to an unannounced "
                "exit, and a longer horizon has nothing to win here: the detectors are already "
                "as early as a predictor could be. The paper's horizon effect needs a "
                "disturbance whose onset a predictor can see before the slip (a slower, "
                "compliant release), which this exit is not")  # fmt: skip
    return "so a model reacting earlier could still gain"


def partner_script_why(root: Path) -> str:
    """The scripted partner responses (`slipguard experiment partner-script`) and their check."""
    from slipguard.experiments.partner_script import drops_by_mode, partner_script_check

    if not (root / "results.jsonl").exists():
        return f"### partner: scripted responses\n\nNo scripted sessions stored in {root}."
    rows = ResultStore(root, readonly=True).rows()
    drops = drops_by_mode(rows)
    table = md_table(["responder", "dropped / sessions"],
                     ([m, f"{d}/{n}"] for m, (d, n) in drops.items()))  # fmt: skip
    check = partner_script_check(rows)
    return ("### partner: scripted responses (how long must a response last?)\n\n"
            "`slipguard experiment partner-script`: slip said one frame per partner move "
            "(onset) or while the partner's hand moves (sustained), the ramped delta(t).\n\n"
            + table + ("\n\n" + checks_md([check]) if check else ""))  # fmt: skip


def stored_physics(root: Path, kind: type | None = None) -> RigPhysics:
    """The rig physics a stored campaign of `kind` (default PlaneCampaign) ran on: its
    campaign.json, read as messages.decode_stored does; the default rig when it is missing."""
    from slipguard.experiments.campaigns import PlaneCampaign

    path = root / "campaign.json"
    if not path.exists():
        return RigPhysics()
    return decode_stored(json.loads(path.read_bytes()), kind or PlaneCampaign).physics


def pdc_ceiling(physics: RigPhysics) -> float | None:
    """The tared Pdc a rig's sensor saturates at: the tanh map's ceiling; None for the FE
    map, whose only ceiling is the ADC's."""
    return BioTacParams().pdc_sat_counts if physics.pdc_law == "tanh" else None


def rig_name(physics: RigPhysics) -> str:
    """A rig in words: its tip law, servo lag and Pdc map, and its sensor model when it is not
    this checkout's (constants.SENSOR_MODEL)."""
    lag = f"{1e3 * physics.servo_lag_s:g} ms servo lag" if physics.servo_lag_s else "no lag"
    sensor = "" if physics.sensor == SENSOR_MODEL else f", sensor model {physics.sensor}"
    return f"tip law {physics.tip_law}, {lag}, Pdc map {physics.pdc_law}{sensor}"


def findings_md(findings: list[tuple[str, str, str]]) -> str:
    return md_table(["the paper found", "we measure", "verdict"], findings)


def checks_md(checks: list[tuple[str, str, str]]) -> str:
    """Falsifiable checks (issue 13): what should hold if the rig and controllers are sound."""
    return md_table(["check", "we measure", "verdict"], checks)


def write_report(
    plane: Path | None,
    partner: Path | None,
    out: Path,
    window: Path | None = None,
    partner_script: Path | None = None,
) -> Path:
    """The report (Markdown, figures beside it) of whichever campaigns are stored."""
    from slipguard.cli.experiment import partner_report, plane_report

    out.parent.mkdir(parents=True, exist_ok=True)
    parts = ["# Grip stabilization on the simulated rig: our campaigns next to the paper",
             "Regenerate with `slipguard report` after `slipguard experiment plane`, "
             "`slipguard experiment partner` and `slipguard experiment window` (all "
             "resumable)."]  # fmt: skip
    for name, root, section, findings in (
        ("plane", plane, plane_report, plane_findings),
        ("partner", partner, partner_report, partner_findings),
    ):
        if root is None or not (root / "results.jsonl").exists():
            parts.append(f"## {name}: no stored campaign at {root}")
            continue
        store = ResultStore(root, readonly=True)  # a running campaign may be appending
        rows = [r for r in store.rows() if r["scenario"] == name]
        if not rows:
            parts.append(f"## {name}: no trials stored yet in {root}")
            continue
        body = section(store)
        for png in sorted(root.glob("*.png")):  # the report travels with its figures
            shutil.copyfile(png, out.parent / f"{name}_{png.name}")
            body = body.replace(f"]({png.name})", f"]({name}_{png.name})")
        parts += [body.replace("# ", "## ", 1), f"### {name}: paper vs ours",
                  findings_md(findings(rows))]  # fmt: skip
        if name == "plane":
            cells = closed_loop(store, rows)  # reads every trace once
            delays = exit_delays(cells)
            parts.append(plane_why(rows, delays, stored_physics(root)))
            parts += [
                "### plane: closed-loop timing and lead on sliding",
                timing_md(cells),
            ]
            if (offline := plane_offline_section(root)) is not None:
                parts.append(offline)
            parts += [quiet_success_md(cells),
                      "### plane: falsifiable checks", checks_md(plane_checks(rows, cells)),
                      full_length_md(cells, pdc_ceiling(stored_physics(root)))]  # fmt: skip
            if window is not None and (window / "results.jsonl").exists():
                parts.append(window_why(window, rows, median_delay(delays), stored_physics(root),
                                        horizon_delays(delays)))  # fmt: skip
    if partner_script is not None:
        parts.append(partner_script_why(partner_script))
    out.write_text("\n\n".join(parts) + "\n")
    return out


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard report`."""
    p = sub.add_parser(
        "report",
        help="one Markdown report of the stored campaigns next to the paper's findings",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--plane", type=Path, default=Path("runs/plane/plane"), help="plane store")
    p.add_argument("--partner", type=Path, default=Path("runs/partner/partner"),
                   help="partner store")  # fmt: skip
    p.add_argument("--window", type=Path, default=Path("runs/window/window"),
                   help="reaction-window store (`slipguard experiment window`)")  # fmt: skip
    scripted = "scripted partner sessions (`slipguard experiment partner-script`)"
    p.add_argument("--partner-script", type=Path, help=scripted,
                   default=Path("runs/partner-script/partner-script"))  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("runs/report.md"), help="report file")
    p.set_defaults(run=lambda args: _run(args))


def _run(args: argparse.Namespace) -> int:
    stores = {"--plane": args.plane, "--partner": args.partner, "--window": args.window,
              "--partner-script": args.partner_script}  # fmt: skip
    if not any((root / "results.jsonl").exists() for root in stores.values()):
        where = ", ".join(f"{flag} {root}" for flag, root in stores.items())
        raise UserError(f"no stored campaign ({where}): run `slipguard experiment plane` "
                        "first, or name the stores")  # fmt: skip
    path = write_report(args.plane, args.partner, args.out, args.window, args.partner_script)
    print(path.read_text())
    print(f"report: {path}")
    return 0
