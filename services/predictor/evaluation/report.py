"""The evaluation report: one Markdown page with tables and PNGs, each next to the paper's finding.

Sections follow the paper: Fig. 7 (classifiers, §4.1), Table 1 (channels, §4.2), Fig. 9 (features,
§4.3), Fig. 10 (horizons, §4.4), then the forest-size trade-off (a Markdown table produced by the
training tools, included when given), class balance and accuracy, and every fit averaged over
objects. Mean +- std are over objects (sample std); "S1/S2" first averages each object's S1 and
S2 scores, as the paper does. Every number comes from the fit records, so the page can be
re-rendered from results.jsonl alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slipguard.constants import FRAME_HZ
from slipguard.markdown import md_table
from slipguard.predictor.classifiers import FOREST_DEFAULTS
from slipguard.predictor.evaluation import plots
from slipguard.predictor.evaluation.lead import NEVER, LeadSummary, summarize
from slipguard.predictor.evaluation.plan import (
    EVAL_N_ESTIMATORS,
    EVAL_TREES_NOTE,
    REPORT,
    RESULTS,
    RESULTS_CSV,
    SPECTRAL_FEATURE,
    EvaluateConfig,
    channel_label,
    classifier_params,
    expand,
    tau_ms,
)

FOREST_TABLE = "forest_tradeoff.md"  # kept in OUT so that a re-render includes it again

PAPER = {
    "fig7": "paper (Fig. 7, §4.1): the SVM is on par with the random forest (the forest slightly "
    "higher on the mean); the spectral detector is much worse; forest F-scores are above 0.7 on "
    "every object and similar across S1, S2 and S3.",
    "table1": "paper (Table 1, §4.2): electrodes dominate (best single channel on 6 of 7 objects, "
    "Pdc best on the marker); Pac and Pdc are fairly good (0.56-0.80); Tac and Tdc are useless "
    "(< 0.25, except Tdc 0.40 on the watering can); x_t beats every single channel everywhere.",
    "fig9": "paper (Fig. 9, §4.3): every feature detects slip well; complex_delta is best under "
    "S1/S2 and under S3; the complex features beat their simple counterparts; windows are no "
    "better than single/delta; Chu's features are worst, and much worse under S3.",
    "fig10": "paper (Fig. 10, §4.4): prediction scores are close to detection; a consistent drop "
    "at tau_f = 15; delta overtakes complex_delta for tau_f >= 10; the complex features drop "
    "more with tau_f; S1/S2 and S3 do not differ significantly.",
}
PAPER_TABLE1_OBJECTS = ("ball", "box", "cup", "marker", "measuring_stick", "tape", "watering_can")
PAPER_TABLE1_COLUMNS = ("E", "Pac", "Pdc", "Tac", "Tdc", "x_t")
PAPER_TABLE1 = np.array(
    [
        [0.793, 0.642, 0.696, 0.161, 0.196, 0.847],
        [0.876, 0.683, 0.702, 0.099, 0.184, 0.925],
        [0.809, 0.614, 0.596, 0.171, 0.072, 0.913],
        [0.718, 0.559, 0.802, 0.249, 0.003, 0.768],
        [0.905, 0.701, 0.665, 0.099, 0.087, 0.936],
        [0.886, 0.617, 0.706, 0.088, 0.053, 0.942],
        [0.667, 0.637, 0.634, 0.172, 0.402, 0.780],
    ]
)


# --- looking up results ---------------------------------------------------------------------


class Results:
    """The rows of the fit records under one label scheme ("" = the evaluation's own), indexed
    by (feature, classifier, tau, strategy, object)."""

    def __init__(
        self, records: Sequence[dict[str, Any]], objects: Sequence[str], labels: str = ""
    ) -> None:
        self.objects = list(objects)
        self.rows = [row for r in records for row in r["rows"] if row.get("labels", "") == labels]
        self._index = {
            (r["feature"], r["classifier"], r["tau"], r["strategy"], r["object"]): r
            for r in self.rows
        }

    def value(
        self, feature: str, clf: str, tau: int, strategy: str, obj: str, metric: str = "f1"
    ) -> float:
        row = self._index.get((feature, clf, tau, strategy, obj))
        v = None if row is None else row.get(metric)
        return float("nan") if v is None else float(v)

    def per_object(
        self, feature: str, clf: str, tau: int, strategies: Sequence[str], metric: str = "f1"
    ) -> np.ndarray:
        """One value per object: the mean over `strategies` (NaN if any is missing)."""
        v = np.array(
            [
                [self.value(feature, clf, tau, s, o, metric) for s in strategies]
                for o in self.objects
            ]
        )
        return v.mean(axis=1) if len(strategies) else np.full(len(self.objects), np.nan)

    def has(self, feature: str, clf: str, tau: int, strategy: str) -> bool:
        return any((feature, clf, tau, strategy, o) in self._index for o in self.objects)


def mean_std(values: np.ndarray) -> tuple[float, float]:
    """Mean and sample std over the finite values (NaN when there are none)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def fmt(x: float, digits: int = 3) -> str:
    return "-" if not np.isfinite(x) else f"{x:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A table as the report's sections join them (a line of its own)."""
    return md_table(header, rows) + "\n"


def fmt_ms(values: np.ndarray) -> str:
    m, s = mean_std(values)
    return "-" if not np.isfinite(m) else f"{m:.3f} ± {s:.3f}"


def _s12(config: EvaluateConfig) -> list[str]:
    return [s for s in ("S1", "S2") if s in config.strategies]


def _stats(res: Results, feature: str, clf: str, tau: int, strategies: Sequence[str]):
    return mean_std(res.per_object(feature, clf, tau, strategies))


def _bar_stats(
    res: Results, pairs: Sequence[tuple[str, str]], strategies: Sequence[str], tau: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Means and stds over objects, one per (feature, classifier) pair."""
    st = np.array([_stats(res, f, c, tau, strategies) for f, c in pairs]).reshape(-1, 2)
    return st[:, 0], st[:, 1]


def _entry(feature: str, clf: str) -> str:
    return f"{clf} · {feature}"


# --- sections -------------------------------------------------------------------------------


def _detectors(config: EvaluateConfig) -> list[tuple[str, str]]:
    """(feature, classifier) pairs of Fig. 7 (forest features, SVM features, spectral)."""
    pairs = [(f, "forest") for f in expand(config.radial_features, config)]
    pairs += [(f, "svm") for f in expand(config.svm_features, config)]
    return pairs + ([(SPECTRAL_FEATURE, "spectral")] if config.spectral else [])


def section_fig7(res: Results, config: EvaluateConfig, out: Path) -> list[str]:
    """Classifier comparison: mean +- std bars and radial per-object plots."""
    s12 = _s12(config)
    pairs = [p for p in _detectors(config) if any(res.has(*p, 0, s) for s in config.strategies)]
    rows, means = [], {}
    for f, clf in pairs:
        m12 = _stats(res, f, clf, 0, s12)
        means[(f, clf)] = m12[0]
        rows.append(
            [
                _entry(f, clf),
                fmt_ms(res.per_object(f, clf, 0, s12)),
                *(fmt_ms(res.per_object(f, clf, 0, [s])) for s in config.strategies),
            ]
        )
    text = ["## 1. Classifier comparison (Fig. 7, §4.1)\n", f"> {PAPER['fig7']}\n"]
    if not pairs:
        return [*text, "No classifier-comparison fits in this run.\n"]
    ranked = sorted(means.items(), key=lambda kv: -np.nan_to_num(kv[1], nan=-1))
    text.append(
        "**here:** S1/S2 mean F-score, best first: "
        + ", ".join(f"{_entry(*k)} {fmt(v)}" for k, v in ranked)
        + ".\n"
    )
    header = ["detector", "S1/S2 mean ± std", *(f"{s}" for s in config.strategies)]
    text.append(_table(header, rows))
    labels = [_entry(f, c) for f, c in pairs]
    parts = {"S1/S2": s12, "S3": ["S3"] if "S3" in config.strategies else []}
    groups = {k: _bar_stats(res, pairs, v) for k, v in parts.items() if v}
    bars = plots.plot_grouped_bars(
        out / "fig7_classifiers.png",
        labels,
        groups,
        "Fig. 7 (bottom): mean ± std over objects, tau_f = 0",
    )
    radial = [
        (f"{c} · {f}", {s: res.per_object(f, c, 0, [s]) for s in config.strategies})
        for f, c in pairs
        if c != "svm"
    ]
    rad = plots.plot_radial(out / "fig7_radial.png", res.objects, radial)
    text += [f"![Fig. 7 bottom]({bars.name})\n", f"![Fig. 7 top]({rad.name})\n"]
    per_obj = [
        [_entry(f, c), s, *(fmt(res.value(f, c, 0, s, o)) for o in res.objects)]
        for f, c in pairs
        for s in config.strategies
    ]
    head = ["detector", "strategy", *res.objects]
    text += ["Per-object F-score (the radial plots' numbers):\n", _table(head, per_obj)]
    return text


def _table1_matrix(res: Results, config: EvaluateConfig) -> tuple[list[str], np.ndarray]:
    cols = [channel_label(c) for c in config.channels] + ["single"]
    m = np.array([[res.value(f, "forest", 0, "S2", o) for f in cols] for o in res.objects])
    return cols, m


def section_table1(res: Results, config: EvaluateConfig, out: Path) -> list[str]:
    """Per-channel relevance under S2 (Table 1), beside the paper's values."""
    cols, m = _table1_matrix(res, config)
    names = [*config.channels, "x_t"]
    text = ["## 2. BioTac channel relevance (Table 1, §4.2)\n", f"> {PAPER['table1']}\n"]
    if not config.channels or not np.isfinite(m[:, :-1]).any():
        return [*text, "No channel fits in this run.\n"]
    single = m[:, :-1]
    best = np.where(
        np.isfinite(single).any(axis=1), np.argmax(np.nan_to_num(single, nan=-1), axis=1), -1
    )
    wins = {c: int(np.sum(best == i)) for i, c in enumerate(config.channels)}
    beats = int(np.sum(m[:, -1] >= np.nanmax(np.nan_to_num(single, nan=-1), axis=1)))
    col_means = {c: mean_std(m[:, i])[0] for i, c in enumerate(names)}
    below = [
        f"{o} ({config.channels[best[i]]} {fmt(single[i, best[i]])} > {fmt(m[i, -1])})"
        for i, o in enumerate(res.objects)
        if best[i] >= 0 and single[i, best[i]] > m[i, -1]
    ]
    text.append(
        "**here:** best single channel per object: "
        + ", ".join(f"{c} {n}/{len(res.objects)}" for c, n in wins.items() if n)
        + f"; x_t >= the best single channel on {beats}/{len(res.objects)} objects"
        + (f" (not on {', '.join(below)})" if below else "")
        + "; column means "
        + ", ".join(f"{c} {fmt(v)}" for c, v in col_means.items())
        + ".\n"
    )
    rows = []
    for i, o in enumerate(res.objects):
        cells = [fmt(v) for v in m[i]]
        if best[i] >= 0:
            cells[best[i]] = f"**{cells[best[i]]}**"
        rows.append([o, *cells])
    rows.append(["mean ± std", *(fmt_ms(m[:, j]) for j in range(m.shape[1]))])
    text.append(
        "F-score of forests trained on one channel (S2, tau_f = 0; bold: best single "
        "channel per object, x_t excluded):\n"
    )
    text.append(_table(["object", *names], rows))
    idx = [PAPER_TABLE1_COLUMNS.index(c) for c in names if c in PAPER_TABLE1_COLUMNS]
    paper = PAPER_TABLE1[:, idx]
    prow = [[o, *(fmt(v) for v in paper[i])] for i, o in enumerate(PAPER_TABLE1_OBJECTS)]
    prow.append(["mean ± std", *(fmt_ms(paper[:, j]) for j in range(paper.shape[1]))])
    text += [
        "The paper's Table 1 (real BioTac), for comparison:\n",
        _table(["object", *[PAPER_TABLE1_COLUMNS[i] for i in idx]], prow),
    ]
    png = plots.plot_channel_heatmaps(
        out / "table1_channels.png",
        names,
        (res.objects, m),
        (PAPER_TABLE1_OBJECTS, PAPER_TABLE1[:, idx]),
    )
    return [*text, f"![Table 1]({png.name})\n"]


def section_fig9(res: Results, config: EvaluateConfig, out: Path) -> list[str]:
    """Feature comparison: mean +- std over objects for S1/S2 and for S3."""
    feats = [
        f
        for f in expand(config.features, config)
        if any(res.has(f, "forest", 0, s) for s in config.strategies)
    ]
    text = ["## 3. Slip detection: feature comparison (Fig. 9, §4.3)\n", f"> {PAPER['fig9']}\n"]
    if not feats:
        return [*text, "No feature-comparison fits in this run.\n"]
    parts = {"S1/S2": _s12(config), "S3": ["S3"] if "S3" in config.strategies else []}
    parts = {k: v for k, v in parts.items() if v}
    stats = {k: [_stats(res, f, "forest", 0, v) for f in feats] for k, v in parts.items()}
    here = []
    for k, st in stats.items():
        i = int(np.nanargmax([np.nan_to_num(m, nan=-1) for m, _ in st]))
        here.append(f"best under {k}: {feats[i]} {fmt(st[i][0])}")
    if "chu" in feats and len(stats) == 2:
        i = feats.index("chu")
        here.append(f"chu {fmt(stats['S1/S2'][i][0])} (S1/S2) -> {fmt(stats['S3'][i][0])} (S3)")
    first = next(iter(stats))
    for rich, plain in (("complex", "single"), ("complex_delta", "delta")):
        if rich in feats and plain in feats:
            d = stats[first][feats.index(rich)][0] - stats[first][feats.index(plain)][0]
            here.append(f"{rich} - {plain} ({first}) {d:+.3f}")
    text.append("**here:** " + "; ".join(here) + ".\n")
    rows = [
        [f, *(fmt_ms(res.per_object(f, "forest", 0, v)) for v in parts.values())] for f in feats
    ]
    text.append(_table(["feature (forest, tau_f = 0)", *parts], rows))
    groups = {
        k: (np.array([m for m, _ in st]), np.array([s for _, s in st])) for k, st in stats.items()
    }
    png = plots.plot_grouped_bars(
        out / "fig9_features.png",
        feats,
        groups,
        "Fig. 9: forest, mean ± std over objects, tau_f = 0",
    )
    return [*text, f"![Fig. 9]({png.name})\n"]


def tau_label(tau: int) -> str:
    return f"{tau} ({tau_ms(tau):g} ms)"


def section_fig10(res: Results, config: EvaluateConfig, out: Path) -> list[str]:
    """Prediction horizons: mean +- std over objects per feature and tau_f."""
    feats = expand(config.horizon_features, config)
    taus = sorted(config.horizons)
    text = ["## 4. Slip prediction: horizons (Fig. 10, §4.4)\n", f"> {PAPER['fig10']}\n"]
    panels: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    rows = []
    for s in config.horizon_strategies:
        lines = {}
        for f in feats:
            st = [_stats(res, f, "forest", t, [s]) for t in taus]
            lines[f] = (np.array([m for m, _ in st]), np.array([d for _, d in st]))
            rows.append([f, s, *(fmt_ms(res.per_object(f, "forest", t, [s])) for t in taus)])
        panels[f"Fig. 10: forest, {s}"] = lines
    if not any(np.isfinite(m).any() for lines in panels.values() for m, _ in lines.values()):
        return [*text, "No horizon fits in this run.\n"]
    here = []
    for title, lines in panels.items():
        best = [
            max(lines, key=lambda f, j=j: np.nan_to_num(lines[f][0][j], nan=-1))
            for j in range(len(taus))
        ]
        here.append(
            f"{title.split(', ')[-1]}: best feature per tau_f "
            + ", ".join(f"{t}: {b}" for t, b in zip(taus, best, strict=True))
        )
        here.append(
            "change tau_f 0 -> "
            + str(taus[-1])
            + ": "
            + ", ".join(f"{f} {fmt(m[0])} -> {fmt(m[-1])}" for f, (m, _) in lines.items())
        )
    if not {"S1", "S2"} <= set(config.horizon_strategies):
        here.append("S1/S2 not fitted for tau_f > 0 (config horizon_strategies), as in Fig. 10")
    text.append("**here:** " + "; ".join(here) + ".\n")
    text.append(_table(["feature", "strategy", *(tau_label(t) for t in taus)], rows))
    png = plots.plot_horizons(
        out / "fig10_horizons.png", taus, [f"{t}\n{tau_ms(t):g} ms" for t in taus], panels
    )
    return [*text, f"![Fig. 10]({png.name})\n"]


def pooled_leads(res: Results, feature: str, tau: int, strategy: str) -> LeadSummary | None:
    """The lead summary of one (feature, tau_f) over every object's test trials (pooled)."""
    rows = [res._index.get((feature, "forest", tau, strategy, o)) for o in res.objects]
    rows = [r for r in rows if r is not None and "leads" in r]
    if not rows:
        return None
    leads = [None if x == NEVER else x for r in rows for x in r["leads"]]
    return summarize(leads, [a for r in rows for a in r["approaches"]])


def false_alarm_rate(res: Results, feature: str, tau: int, strategy: str) -> float:
    """Pooled fp / (fp + tn) of the test frames: "slip" said where the target is static."""
    rows = [res._index.get((feature, "forest", tau, strategy, o)) for o in res.objects]
    fp = sum(r["fp"] for r in rows if r is not None)
    tn = sum(r["tn"] for r in rows if r is not None)
    return fp / (fp + tn) if fp + tn else float("nan")


def section_lead(res: Results, config: EvaluateConfig) -> list[str]:
    """Lead time: frames from the first slip said to the true onset of sliding, per tau_f."""
    feats = expand(config.horizon_features, config)
    taus = sorted(config.horizons)
    text = [
        "## 5. Lead time: does prediction predict?\n",
        "On the test trials with a slip onset (the first run of >= 3 frames of true sliding) "
        "after static contact (a slide on touching down cannot be announced), "
        'the frames between the first "slip" the model says, read from at most tau_f frames '
        "before the onset (and not before the static approach to it), and the onset: positive "
        "= ahead of the slip, 0 = on its first frame; the most a lead can be is that window "
        "(tau_f, or a shorter approach), so a detector leads by 0 at best. Earlier answers are "
        "false alarms: the share of test frames with a static target that the model calls "
        "slip. A horizon that leads by no more than tau_f = 0 is not predicting.\n",
    ]
    rows, verdicts = [], []
    for s in config.horizon_strategies:
        for f in feats:
            base = pooled_leads(res, f, 0, s)
            for t in taus:
                lead = pooled_leads(res, f, t, s)
                if lead is None:
                    continue
                rows.append([f, s, tau_label(t), str(lead.n),
                             f"{fmt(lead.median, 0)} [{fmt(lead.q1, 0)}, {fmt(lead.q3, 0)}]",
                             f"{fmt(100 * lead.ahead, 0)}%", str(lead.missed),
                             fmt(lead.approach, 0),
                             f"{fmt(100 * false_alarm_rate(res, f, t, s), 1)}%"])  # fmt: skip
                if t > 0 and base is not None:
                    verdicts.append(lead_verdict(f, s, t, lead, base))
    if not rows:
        return [*text, "No lead times in this run (results of an earlier version).\n"]
    text.append(_table(["feature", "strategy", "tau_f", "trials", "lead median [q1, q3]",
                        "ahead", "missed", "window", "false alarms"], rows))  # fmt: skip
    return [*text, "\n".join(f"- {v}" for v in verdicts) + "\n"]


def section_labels(
    records: Sequence[dict[str, Any]], config: EvaluateConfig, meta: dict[str, Any]
) -> list[str]:
    """Fig. 10's fits under the evaluation's labels next to each compared scheme: F-score
    (mean over objects) and median lead, per feature and tau_f."""
    ours = meta.get("labels") or "as collected"
    schemes = [s for s in config.compare_labels if s != config.labels]
    text = [
        "## 5b. Labels side by side\n",
        f"The same fits trained and scored on this evaluation's labels ({ours}) and on "
        f"{', '.join(schemes) or 'no other scheme'}. Slip frames in contact per scheme: "
        + ", ".join(f"{k} {v}" for k, v in meta.get("label_counts", {}).items())
        + ". The lead is measured against the skin's true sliding under every scheme.\n",
    ]
    if not schemes:
        return text
    objects = meta.get("objects", [])
    by = {"": Results(records, objects)} | {s: Results(records, objects, s) for s in schemes}
    header = ["feature", "strategy", "tau_f"]
    header += [f"F ({ours if s == '' else s})" for s in by]
    header += [f"lead ({ours if s == '' else s})" for s in by]
    rows = []
    for st in config.horizon_strategies:
        for f in expand(config.horizon_features, config):
            for t in sorted(config.horizons):
                fs = [fmt_ms(res.per_object(f, "forest", t, [st])) for res in by.values()]
                leads = [pooled_leads(res, f, t, st) for res in by.values()]
                rows.append([f, st, tau_label(t), *fs,
                             *(fmt(x.median, 0) if x else "-" for x in leads)])  # fmt: skip
    return [*text, _table(header, rows)]


def lead_verdict(feature: str, strategy: str, tau: int, lead: LeadSummary,
                 base: LeadSummary) -> str:  # fmt: skip
    """Predicting when the median lead exceeds the detector's (tau_f = 0) by a frame or more."""
    if not (np.isfinite(lead.median) and np.isfinite(base.median)):
        return f"{feature} {strategy} tau_f {tau}: no lead to compare (missed every onset)"
    gain = lead.median - base.median
    word = "predicts" if gain >= 1 else "does not predict"
    return (
        f"{feature} {strategy} tau_f {tau}: {word}: median lead {fmt(lead.median, 0)} frames "
        f"against {fmt(base.median, 0)} at tau_f 0 ({gain:+.0f})"
    )


def section_forest(forest_table: str | None) -> list[str]:
    """The forest-size trade-off table, produced elsewhere (training tools), or a placeholder."""
    text = [
        "## 6. Forest size trade-off\n",
        "> paper: no forest-size study (the original code grew 200 unbounded trees); the "
        "size/accuracy/latency trade-off of the served forests is this project's.\n",
    ]
    if forest_table:
        return [*text, forest_table.strip() + "\n"]
    return [
        *text,
        "_Not provided: pass `--forest-table FILE.md` (or `forest_table=` to "
        "`evaluate`/`render`) to include the table here._\n",
    ]


def section_balance(res: Results, config: EvaluateConfig) -> list[str]:
    """Slip fraction and accuracy beside F-score, per object (forest, single, tau 0)."""
    text = [
        "## 7. Class balance: accuracy beside F-score (§3.5)\n",
        "> paper: the data set is unbalanced (slip is a small part of each trial); an "
        "all-not-slip classifier scores > 90 % accuracy, hence the F-score.\n",
    ]
    rows = []
    for o in res.objects:
        for s in config.strategies:
            v = {
                m: res.value("single", "forest", 0, s, o, m)
                for m in (
                    "slip_fraction",
                    "train_slip_fraction",
                    "precision",
                    "recall",
                    "f1",
                    "accuracy",
                    "n_test",
                )
            }
            if not np.isfinite(v["n_test"]):
                continue
            rows.append(
                [
                    o,
                    s,
                    f"{int(v['n_test'])}",
                    fmt(v["slip_fraction"]),
                    fmt(v["train_slip_fraction"]),
                    fmt(v["precision"]),
                    fmt(v["recall"]),
                    fmt(v["f1"]),
                    fmt(v["accuracy"]),
                    fmt(1 - v["slip_fraction"]),
                ]
            )
    if not rows:
        return [*text, "No forest/single fits in this run.\n"]
    fr = np.array([float(r[3]) for r in rows if r[3] != "-"])
    text.append(
        f"**here:** slip fraction of the test frames {fmt(fr.min())}-{fmt(fr.max())} "
        "(contact frames only), so accuracy and F-score are closer than in the paper.\n"
    )
    head = [
        "object",
        "strategy",
        "test frames",
        "slip frac. (test)",
        "slip frac. (train)",
        "precision",
        "recall",
        "F-score",
        "accuracy",
        "all-not-slip acc.",
    ]
    return [*text, "Forest on the single element feature, tau_f = 0:\n", _table(head, rows)]


def section_all(res: Results) -> list[str]:
    """Every (classifier, feature, tau, strategy): means over objects of every metric."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in res.rows:
        groups.setdefault((r["classifier"], r["feature"], r["tau"], r["strategy"]), []).append(r)
    rows = []
    for (clf, f, tau, s), rs in groups.items():
        col = {
            m: np.array([np.nan if r[m] is None else r[m] for r in rs], float)
            for m in ("f1", "precision", "recall", "accuracy", "slip_fraction", "n_train")
        }
        notes = sorted({r["note"] for r in rs if r["note"]})
        rows.append(
            [
                clf,
                f,
                tau_label(tau),
                s,
                str(len(rs)),
                fmt_ms(col["f1"]),
                fmt(mean_std(col["precision"])[0]),
                fmt(mean_std(col["recall"])[0]),
                fmt(mean_std(col["accuracy"])[0]),
                fmt(mean_std(col["slip_fraction"])[0]),
                f"{mean_std(col['n_train'])[0]:.0f}",
                "; ".join(notes),
            ]
        )
    head = [
        "classifier",
        "feature",
        "tau_f",
        "strategy",
        "objects",
        "F-score",
        "precision",
        "recall",
        "accuracy",
        "slip frac.",
        "train frames",
        "notes",
    ]
    return [
        "## Appendix: every fit, averaged over objects\n",
        f"Per-object rows (counts tp/fp/fn/tn too) are in `{RESULTS_CSV}`.\n",
        _table(head, rows),
    ]


def section_setup(
    res: Results, config: EvaluateConfig, meta: dict[str, Any], n_records: int
) -> list[str]:
    """What was fitted and how: dataset, classifier parameters, horizons, run time."""
    forest = classifier_params(config, "forest")
    changed = {k: v for k, v in forest.items() if FOREST_DEFAULTS.get(k) != v}
    runs = meta.get("runs", [])
    wall = sum(r["seconds"] for r in runs)
    fits = sum(r["fits"] for r in runs)
    last = runs[-1] if runs else {}
    taus = ", ".join(tau_label(t) for t in sorted(config.horizons))
    lines = [
        "## Setup\n",
        f"- dataset: `{meta.get('dataset') or '?'}`, {meta.get('n_trials', '?')} trials, "
        f"{meta.get('n_frames', '?')} frames; objects: {', '.join(res.objects)}; fixed split "
        "7 train / 3 test trials per (object, pressure, procedure) (§3.3).",
        f"- random forest: {forest}"
        + (
            f" (differs from classifiers.FOREST_DEFAULTS in {changed}; FOREST_DEFAULTS = "
            f"{FOREST_DEFAULTS})"
            if changed
            else " (= classifiers.FOREST_DEFAULTS)"
        )
        + f"; seed {config.seed}"
        + (f" ({EVAL_TREES_NOTE})." if forest["n_estimators"] == EVAL_N_ESTIMATORS else "."),
        f"- SVM: {classifier_params(config, 'svm')} on standardised features (eq. 8); spectral: "
        "30-200 Hz Pac band energy over a threshold maximising the training F-score (§2.4).",
        f"- horizons tau_f: {taus} (frames at {FRAME_HZ} Hz; 1 frame = 10 ms). The paper's "
        "text gives 5, 10, 15, 20 steps as 0.005-0.02 s, which does not match its own 100 Hz "
        "rate: 5 frames are 50 ms. Targets are the labels at t + tau_f; a frame is kept when "
        "its own label and its target are contact labels.",
        "- strategies (§3.4): S1 trains on the object's training trials, S2 on every object's, "
        "S3 on every other object's (the object never seen); all test on the object's test "
        "trials. S2 is one model scored on every object.",
        "- metrics (§3.5): slip-class precision, recall, F-score (eq. 12-14), accuracy; mean ± "
        "sample std over objects; S1/S2 = the mean of each object's S1 and S2 scores.",
        f"- fits: {n_records} of {meta.get('planned', n_records)} planned present; run time "
        f"{wall / 60:.1f} min wall for {fits} fits over {len(runs)} run(s) "
        f"(last: {last.get('workers', '?')} worker process(es), forest n_jobs "
        f"{last.get('forest_n_jobs', '?')}). Results: `{RESULTS}` (per fit), `{RESULTS_CSV}`.",
    ]
    return ["\n".join(lines) + "\n"]


def write_report(
    out: Path,
    records: Sequence[dict[str, Any]],
    config: EvaluateConfig,
    meta: dict[str, Any],
    forest_table: str | None = None,
) -> Path:
    """Write OUT/report.md and its PNGs from the fit records; returns the report's path."""
    out = Path(out)
    stored = out / FOREST_TABLE
    if forest_table is not None:
        stored.write_text(forest_table)
    elif stored.exists():
        forest_table = stored.read_text()
    res = Results(records, meta.get("objects", []))
    text = [
        "# Offline evaluation of the slip predictors (paper §3.4-3.5, §4.1-4.4)\n",
        "Simulated BioTac data: compare the *patterns* with the paper's real-sensor results, "
        "not the absolute numbers. Each section starts with the paper's finding (quoted) and "
        "this run's (**here**).\n",
        *section_setup(res, config, meta, len(records)),
        *section_fig7(res, config, out),
        *section_table1(res, config, out),
        *section_fig9(res, config, out),
        *section_fig10(res, config, out),
        *section_lead(res, config),
        *section_labels(records, config, meta),
        *section_forest(forest_table),
        *section_balance(res, config),
        *section_all(res),
    ]
    path = out / REPORT
    path.write_text("\n".join(text))
    return path
