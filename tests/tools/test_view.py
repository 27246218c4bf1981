"""`slipguard view`: a Foxglove WebSocket client (the `websockets` library speaking the
protocol's `foxglove.sdk.v1`) sees every stream of a live bus as a channel with its schema and
receives each message as the JSON of the strictly decoded message; the layout names only
channels and fields that exist."""

from __future__ import annotations

import asyncio
import json
import struct
import time

import msgspec
import numpy as np
import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st

from slipguard.bus.config import endpoint, free_ports, zenoh_config
from slipguard.bus.keys import Keys
from slipguard.messages import ArmState, SlipPrediction, VelocityCommand, encode
from slipguard.testing.heartbeat import rest_frame
from slipguard.tools.demo import DETECTOR, PREDICTOR
from slipguard.tools.view import (
    FULL_SCALE_COUNTS,
    electrode_colors,
    fingertip_scene,
    layout,
    serve,
)

websockets = pytest.importorskip("websockets")  # the test extra installs it
PREFIX = "slipguard/view"
KEYS = Keys(PREFIX)
SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk's server speaks (Foxglove's app too)
FINGERTIP = f"/{PREFIX}/sensor/index/fingertip"  # the drawn fingertip (foxglove.SceneUpdate)


def messages() -> dict[str, msgspec.Struct]:
    pred = SlipPrediction(
        seq=3,
        stamp_ns=30,
        model=PREDICTOR,
        horizon_frames=10,
        probability=0.75,
        slip=True,
        contact=True,
        latency_ns=1000,
    )
    return {
        KEYS.frame("index"): rest_frame(3, 30),
        KEYS.slip("index", PREDICTOR): pred,
        KEYS.cmd("index"): VelocityCommand(seq=3, stamp_ns=30, linear=[0.0, 0.0, 0.02],
                                           mode="stabilize"),
        KEYS.arm_state(): ArmState(seq=3, stamp_ns=30, joints=[0.0] * 7,
                                   tip_position=[0.1, 0.2, 0.3],
                                   tip_orientation=[0.0, 0.0, 0.0, 1.0],
                                   tip_velocity=[0.0, 0.0, 0.0]),
    }  # fmt: skip


async def watch(port: int, publish) -> tuple[dict, dict[str, bytes]]:
    """Connect, subscribe to every advertised channel, publish, and collect one message each."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as ws:
        channels: dict[int, dict] = {}
        got: dict[str, bytes] = {}
        publish()  # the first sample of each key makes its channel
        deadline = time.monotonic() + 60
        subscribed: set[int] = set()
        wanted = {f"/{k}" for k in messages()} | {FINGERTIP}
        while not wanted <= set(got) and time.monotonic() < deadline:
            try:
                m = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                publish()  # again, now that we may have subscribed
                continue
            if isinstance(m, str):
                op = json.loads(m)
                if op["op"] == "advertise":
                    channels.update({c["id"]: c for c in op["channels"]})
                elif op["op"] == "status" and op["message"].startswith("Unknown channel ID: "):
                    # foxglove-sdk sends an advertisement before it records the channel as
                    # advertised to this client; a subscribe that lands in between is refused
                    # (connected_client.rs, advertise_channels), so a client subscribes again.
                    subscribed.discard(int(op["message"].rsplit(" ", 1)[1]))
                new = [c for c in channels if c not in subscribed]
                if new:
                    subscribed.update(new)
                    await ws.send(
                        json.dumps(
                            {
                                "op": "subscribe",
                                "subscriptions": [{"id": c, "channelId": c} for c in new],
                            }
                        )
                    )
            else:  # binary opcode 1: message data, subscription id, log time, payload
                opcode, sub = struct.unpack_from("<BI", m)
                assert opcode == 1
                got.setdefault(channels[sub]["topic"], m[13:])
        return {c["topic"]: c for c in channels.values()}, got


def test_a_foxglove_client_sees_every_stream_as_a_channel_with_its_messages():
    ep = endpoint(free_ports(1)[0])
    with (zenoh.open(zenoh_config("peer", [ep], [])) as bus,
          zenoh.open(zenoh_config("peer", [], [ep])) as tool):  # fmt: skip
        server, view = serve(tool, PREFIX, "127.0.0.1", 0)
        try:
            time.sleep(0.5)  # the two sessions have met
            bus.put(KEYS.frame("index"), b"\xc1 not msgpack")  # rejected, never served

            def publish() -> None:
                for key, message in messages().items():
                    bus.put(key, encode(message))

            channels, got = asyncio.run(watch(server.port, publish))
        finally:
            server.stop()
    for key, message in messages().items():
        topic = f"/{key}"
        assert channels[topic]["schemaName"] == type(message).__name__
        assert channels[topic]["encoding"] == "json"
        assert json.loads(channels[topic]["schema"])["type"] == "object"
        assert got[topic] == msgspec.json.encode(message), topic
    assert view.rejected[KEYS.frame("index")] == 1
    assert channels[FINGERTIP]["schemaName"] == "foxglove.SceneUpdate"
    rest = np.asarray(rest_frame(3, 30).electrodes, float)  # no baseline: the first frame
    expected = fingertip_scene("biotac_index", rest_frame(3, 30).electrodes, rest).encode()
    assert got[FINGERTIP] == expected


@given(st.lists(st.floats(-5000, 5000), min_size=1, max_size=19))
def test_electrode_colours_go_from_blue_at_rest_to_red_at_full_scale_either_way(change):
    rgb = electrode_colors(np.array(change))
    assert rgb.shape == (len(change), 3) and ((rgb >= 0) & (rgb <= 1)).all()
    np.testing.assert_allclose(rgb, electrode_colors(-np.array(change)))
    np.testing.assert_allclose(electrode_colors(np.array([0.0, FULL_SCALE_COUNTS])),
                               [[0.0, 0.2, 1.0], [1.0, 0.0, 0.0]])  # fmt: skip


def test_the_layout_names_only_channels_and_fields_the_view_serves():
    from slipguard.data.mcap import json_schema
    from slipguard.messages import BioTacFrame

    kinds = {f"/{KEYS.frame('index')}": BioTacFrame, f"/{KEYS.cmd('index')}": VelocityCommand,
             f"/{KEYS.arm_state()}": ArmState, f"/{KEYS.slip('index', PREDICTOR)}": SlipPrediction,
             f"/{KEYS.slip('index', DETECTOR)}": SlipPrediction}  # fmt: skip
    config = layout(PREFIX, "index", [PREDICTOR, DETECTOR])
    paths = [p["value"] for panel in config["configById"].values()
             for p in panel.get("paths", [])]  # fmt: skip
    assert len(paths) >= 19 + 2 + 2 + 4 + 3 + 3 + 1
    for path in paths:
        topic, field = path.split(".", 1)
        schema = json.loads(json_schema(kinds[topic]))
        assert field.split("[")[0] in schema["properties"], path

    def panels(node) -> list[str]:
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert sorted(panels(config["layout"])) == sorted(config["configById"])


def test_the_committed_layout_is_the_one_view_writes_for_the_demo(tmp_path):
    from pathlib import Path

    from slipguard.cli import main

    out = tmp_path / "layout.json"
    assert main(["view", "--layout", str(out)]) == 0
    committed = Path(__file__).parents[2] / "deploy/foxglove/slipguard.json"
    assert json.loads(committed.read_text()) == json.loads(out.read_text())
