"""Plain-text summaries of datasets for the terminal and the README demo."""

from __future__ import annotations

from typing import Any

from slipguard.markdown import md_table


def summary_table(manifest: dict[str, Any]) -> str:
    """Per-procedure trial, frame and label counts: the slip frames of the stored labels and of
    each scheme (sliding, tangential, paper), the stored labels' disagreement with sliding, and
    the share of survey frames (the slide, or the static hold) the pressure loop held within
    +-50% of the target and lost the contact in."""
    header = ["procedure", "trials", "reached target", "frames", "contact", "slip", "static",
              "sliding", "tangential", "paper", "label != sliding", "survey held",
              "survey no contact"]  # fmt: skip
    return md_table(header, (
        [procedure, s["trials"], s["reached_target"], s["frames"], s["contact"], s["slip"],
         s["static"], s.get("slip_sliding", "-"), s.get("slip_tangential", "-"),
         s.get("slip_paper", "-"), f"{100 * s['disagreement']:.1f}%",
         _share(s, "survey_in_band"), _share(s, "survey_no_contact")]
        for procedure, s in manifest.get("summary", {}).items()
    ))  # fmt: skip


def _share(summary: dict[str, Any], key: str) -> str:
    """A survey count as a share of the survey's frames ("-" where none were recorded)."""
    frames = summary.get("survey_frames", 0)
    return f"{100 * summary[key] / frames:.0f}%" if frames else "-"
