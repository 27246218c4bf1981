"""Wire messages: round trips and strict rejection of bad payloads (docs/design.md §4)."""

import contextlib
import math

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slipguard.messages import (
    SCHEMA_VERSION,
    ArmState,
    BioTacFrame,
    ContactState,
    MessageError,
    VelocityCommand,
    decode,
    encode,
)

counts = st.integers(0, 4095)
finite = st.floats(-1e6, 1e6, allow_nan=False)
vec3 = st.lists(finite, min_size=3, max_size=3)

frames = st.builds(
    BioTacFrame,
    seq=st.integers(0, 2**40),
    stamp_ns=st.integers(0, 2**62),
    electrodes=st.lists(counts, min_size=19, max_size=19),
    pac=st.lists(counts, min_size=22, max_size=22),
    pdc=counts,
    tdc=counts,
    tac=counts,
)


def frame_dict(**override):
    base = {
        "seq": 3,
        "stamp_ns": 30_000_000,
        "electrodes": [3200] * 19,
        "pac": [2040] * 22,
        "pdc": 800,
        "tdc": 1935,
        "tac": 2055,
    }
    base.update(override)
    return base


@given(frames)
def test_frame_round_trip(frame):
    assert decode(BioTacFrame, encode(frame)) == frame


@given(st.builds(VelocityCommand, seq=st.integers(0, 2**31), stamp_ns=st.integers(0, 2**62),
                 linear=vec3, angular=vec3))  # fmt: skip
def test_command_round_trip(cmd):
    assert decode(VelocityCommand, encode(cmd)) == cmd


@pytest.mark.parametrize(
    "override, problem",
    [
        ({"electrodes": [3200] * 18}, "electrodes"),
        ({"pac": [2040] * 23}, "pac"),
        ({"pdc": 4096}, "pdc"),
        ({"pdc": -1}, "pdc"),
        ({"pdc": 800.5}, "pdc"),
        ({"seq": "3"}, "seq"),
        ({"version": SCHEMA_VERSION + 1}, "version"),
        ({"extra": 1}, "extra"),
        ({"sensor_id": "x" * 129}, "sensor_id"),  # names are short: no 100 MB sensor_id
        ({"serial": "x" * 10**6}, "serial"),
    ],
)
def test_frame_rejects_bad_fields(override, problem):
    payload = msgspec.msgpack.encode(frame_dict(**override))
    with pytest.raises(MessageError, match=problem) as err:
        decode(BioTacFrame, payload)
    assert str(err.value).startswith("bad BioTacFrame message:")
    assert "\n" not in str(err.value)


def test_missing_field_is_named():
    payload = frame_dict()
    del payload["pdc"]
    with pytest.raises(MessageError, match="pdc"):
        decode(BioTacFrame, msgspec.msgpack.encode(payload))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_rejected(bad):
    payload = msgspec.msgpack.encode({"seq": 1, "stamp_ns": 2, "linear": [0.0, bad, 0.0]})
    with pytest.raises(MessageError, match="non-finite"):
        decode(VelocityCommand, payload)


def test_non_finite_nested_substep_rejected():
    good = {
        "seq": 0,
        "stamp_ns": 0,
        "normal_force": [0.0] * 22,
        "tangential_force": [[0.0, 0.0, 0.0]] * 22,
        "point": [[0.0, 0.0, 0.0]] * 22,
        "normal": [[0.0, 0.0, 1.0]] * 22,
        "slip_velocity": [[0.0, 0.0, 0.0]] * 22,
        "motor_speed": [0.0] * 22,
    }
    decode(ContactState, msgspec.msgpack.encode(good))  # valid
    bad = dict(good, point=[[0.0, 0.0, 0.0]] * 21 + [[0.0, math.nan, 0.0]])
    with pytest.raises(MessageError, match="point"):
        decode(ContactState, msgspec.msgpack.encode(bad))


@settings(max_examples=200)
@given(
    st.lists(
        st.lists(st.floats(-1.7e308, 1.7e308), min_size=3, max_size=3), min_size=22, max_size=22
    ),  # fmt: skip
    st.integers(0, 21),
    st.integers(0, 2),
    st.sampled_from([None, math.nan, math.inf, -math.inf]),
)
def test_finiteness_is_judged_per_number_not_by_the_sum(point, k, axis, bad):
    """Finite numbers whose sum overflows are accepted; one non-finite number anywhere is not."""
    if bad is not None:
        point[k][axis] = bad
    payload = {
        "seq": 0,
        "stamp_ns": 0,
        "normal_force": [1e308] * 22,  # sums to inf: still every number is finite
        "tangential_force": point,
        "point": point,
        "normal": [[0.0, 0.0, 1.0]] * 22,
        "slip_velocity": point,
        "motor_speed": [0.0] * 22,
    }
    if bad is None:
        assert decode(ContactState, msgspec.msgpack.encode(payload)).point == point
    else:
        with pytest.raises(MessageError, match="non-finite"):
            decode(ContactState, msgspec.msgpack.encode(payload))


def test_wrong_message_type_rejected():
    cmd = VelocityCommand(seq=1, stamp_ns=2, linear=[0.0, 0.0, 0.1])
    with pytest.raises(MessageError, match="BioTacFrame"):
        decode(BioTacFrame, encode(cmd))
    with pytest.raises(MessageError, match="ArmState"):
        decode(ArmState, encode(cmd))


@settings(max_examples=300)
@given(st.binary(max_size=300))
def test_random_bytes_never_escape_as_other_errors(data):
    for kind in (BioTacFrame, VelocityCommand, ArmState, ContactState):
        with contextlib.suppress(MessageError):
            decode(kind, data)


@given(frames, st.integers(0, 215))
def test_truncated_frames_rejected(frame, cut):
    payload = encode(frame)
    with pytest.raises(MessageError):
        decode(BioTacFrame, payload[: min(cut, len(payload) - 1)])


def test_a_payload_above_the_limit_is_refused_before_decoding():
    from slipguard.messages import MAX_PAYLOAD_BYTES, ModelSwap

    big = b"\x00" * (MAX_PAYLOAD_BYTES + 1)
    with pytest.raises(MessageError, match="bytes, above"):
        decode(BioTacFrame, big)
    swap = msgspec.msgpack.encode({"card": b"{}", "onnx": b"\x00" * (64 * 2**20 + 1)})
    with pytest.raises(MessageError, match="onnx"):
        decode(ModelSwap, swap)


def test_stored_physics_without_a_later_key_decodes_as_the_rig_it_ran(monkeypatch):
    """A store that recorded `physics` before `pdc_law` existed ran the tanh Pdc map; one
    without `physics` at all ran LEGACY_PHYSICS; a recorded key is kept as recorded."""
    from slipguard.experiments.campaigns import PlaneCampaign
    from slipguard.messages import LEGACY_PHYSICS, PHYSICS_ADDED, decode_stored

    before = {"physics": {"tip_law": "biotac-fem", "servo_lag_s": 0.05}}
    got = decode_stored(before, PlaneCampaign).physics
    assert (got.tip_law, got.servo_lag_s, got.pdc_law) == ("biotac-fem", 0.05, "tanh")
    assert PHYSICS_ADDED["pdc_law"] == "tanh"
    monkeypatch.setitem(PHYSICS_ADDED, "pdc_law", "biotac-fem")  # the merge, not the default
    assert decode_stored(before, PlaneCampaign).physics.pdc_law == "biotac-fem"
    monkeypatch.undo()
    assert decode_stored({}, PlaneCampaign).physics == LEGACY_PHYSICS
    assert got.sensor == LEGACY_PHYSICS.sensor == PHYSICS_ADDED["sensor"] == "unrecorded"
    fem = {"physics": {**before["physics"], "pdc_law": "biotac-fem"}}
    assert decode_stored(fem, PlaneCampaign).physics.pdc_law == "biotac-fem"
    with pytest.raises(msgspec.ValidationError, match="pdc_law"):
        decode_stored({"physics": {"pdc_law": "linear"}}, PlaneCampaign)
    with pytest.raises(msgspec.ValidationError, match="physics"):  # not a table: named
        decode_stored({"physics": None}, PlaneCampaign)


def test_the_finiteness_check_looks_at_every_field_that_can_hold_a_float():
    from typing import Annotated, Literal

    from msgspec import Meta

    from slipguard.messages import Material, _may_hold_float

    can = [float, list[float], list[list[float]], float | None, Annotated[float, Meta(ge=0)],
           Literal[0.5, 1], dict[str, float], tuple[int, float], list, object]  # fmt: skip
    cannot = [int, bool, str, bytes, list[int], Literal["a", 1], int | None, Material,
              Annotated[list[int], Meta(max_length=3)]]  # fmt: skip
    assert [t for t in can if not _may_hold_float(t)] == []
    assert [t for t in cannot if _may_hold_float(t)] == []
