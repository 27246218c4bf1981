"""The one Markdown table helper of the reports and benchmarks."""

from hypothesis import given
from hypothesis import strategies as st

from slipguard.markdown import md_table


@given(st.lists(st.text(alphabet="abc xyz", min_size=1, max_size=6), min_size=1, max_size=5),
       st.integers(0, 4))  # fmt: skip
def test_a_markdown_table_has_a_header_a_separator_and_a_line_per_row(header, n):
    rows = [[f"{i}.{j}" for j in range(len(header))] for i in range(n)]
    lines = md_table(header, rows).split("\n")
    assert len(lines) == n + 2 and lines[1] == "|" + "---|" * len(header)
    assert all(line.startswith("| ") and line.endswith(" |") for line in lines[:1] + lines[2:])
    assert [line[2:-2].split(" | ") for line in lines[2:]] == rows
