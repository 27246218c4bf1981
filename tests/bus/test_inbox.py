"""The shell's inbox (bus/inbox.py) on its own: oldest item first across lanes, evicted and
taken items skipped, the arrival record compacted when a stalled loop lets it grow."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from slipguard.bus import inbox as ib


def drain(box: ib.Inbox) -> list[tuple[str, int]]:
    out = []
    while (got := box.pop(0.0)) is not None:
        out.append((got[0].key, got[1]))
    return out


@given(st.lists(st.tuples(st.integers(0, 3), st.booleans()), max_size=60),
       st.integers(1, 4))  # fmt: skip
def test_pop_gives_what_is_left_in_arrival_order(ops, capacity):
    """Pushes (and out-of-turn takes) on four lanes of a capacity: the pops give exactly the
    items still in the lanes, oldest arrival first, as a merge of the lanes would."""
    dropped = []
    box = ib.Inbox(lambda lane, item: dropped.append(item))
    lanes = [box.lane(f"k{i}", capacity, print) for i in range(4)]
    for n, (i, take) in enumerate(ops):
        if take:
            box.take_heads([lanes[i], lanes[(i + 1) % 4]])
        else:
            box.push(lanes[i], n)
    left = sorted((n, lane.key) for lane in lanes for _, n in lane.items)
    assert drain(box) == [(key, n) for n, key in left]
    assert box.queued() == 0


def test_heads_are_taken_in_arrival_order_and_only_before_what_waits_elsewhere():
    box = ib.Inbox(lambda lane, item: None)
    control, a, b = (box.lane(k, None, print) for k in ("control", "a", "b"))
    box.push(b, "b0")
    box.push(a, "a0")
    box.push(a, "a1")
    box.push(control, "swap")  # came after b0 and a0: they may still be batched
    box.push(b, "b1")
    got = box.take_heads([a, b])
    assert [(lane.key, item) for lane, item in got] == [("b", "b0"), ("a", "a0")]
    assert [item for _, item in box.take_heads([a, b])] == ["a1"]  # b1 came after the swap
    assert box.take_heads([a, b]) == []
    assert drain(box) == [("control", "swap"), ("b", "b1")]


def test_a_latest_lane_and_a_full_lane_leave_no_stale_pop():
    box = ib.Inbox(lambda lane, item: None)
    latest = box.lane("cmd", None, print, latest=True)
    fifo = box.lane("frames", 2, print)
    for n in range(5):
        box.push(latest, n)
        box.push(fifo, 10 + n)
    assert drain(box) == [("frames", 13), ("cmd", 4), ("frames", 14)]


def test_the_arrival_record_is_compacted_when_the_loop_stalls(monkeypatch):
    monkeypatch.setattr(ib, "ORDER_COMPACT", 50)
    box = ib.Inbox(lambda lane, item: None)
    latest = box.lane("cmd", None, print, latest=True)
    other = box.lane("frames", None, print)
    box.push(other, -1)
    for n in range(500):  # nobody pops: only one command is kept
        box.push(latest, n)
    assert len(box._order) <= 51
    assert drain(box) == [("frames", -1), ("cmd", 499)]


def test_many_waiting_items_do_not_compact_on_every_push(monkeypatch):
    """A lockstep flood: more items wait than the compaction threshold; the record is rebuilt
    only when stale entries make up half of it, not on every push."""
    monkeypatch.setattr(ib, "ORDER_COMPACT", 50)
    box = ib.Inbox(lambda lane, item: None)
    lane = box.lane("frames", None, print)
    sorts = []
    real = ib.sorted if hasattr(ib, "sorted") else sorted
    monkeypatch.setattr(ib, "sorted", lambda *a, **k: sorts.append(1) or real(*a, **k),
                        raising=False)  # fmt: skip
    for n in range(300):
        box.push(lane, n)
    assert sorts == []  # every entry is live
    assert drain(box) == [("frames", n) for n in range(300)]
