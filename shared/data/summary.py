"""Plain-text summaries of datasets for the terminal and the README demo."""

from __future__ import annotations

from typing import Any

from slipguard.markdown import md_table


def summary_table(manifest: dict[str, Any]) -> str:
    """Per-procedure trial, frame and label counts: the slip frames of the stored labels and of
    each scheme (sliding, tangential, paper), and the stored labels' disagreement with sliding."""
    header = ["procedure", "trials", "reached target", "frames", "contact", "slip", "static",
              "sliding", "tangential", "paper", "label != sliding"]  # fmt: skip
    return md_table(header, (
        [procedure, s["trials"], s["reached_target"], s["frames"], s["contact"], s["slip"],
         s["static"], s.get("slip_sliding", "-"), s.get("slip_tangential", "-"),
         s.get("slip_paper", "-"), f"{100 * s['disagreement']:.1f}%"]
        for procedure, s in manifest.get("summary", {}).items()
    ))  # fmt: skip
