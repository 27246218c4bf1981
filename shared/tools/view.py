"""`slipguard view`: the running stack, live in Foxglove (a Foxglove WebSocket server).

Subscribes to every stream of docs/design.md §4 under the prefix and serves each concrete key
as a Foxglove channel `/<key>`: the message decoded strictly (the key's type, as `record` and
`echo` do), re-encoded as JSON with the type's JSON Schema (the schemas of the MCAP files), log
time the wall clock. So the BioTac frames (19 electrodes, Pdc, Pac, Tdc, Tac), every served
model's probability and class, the controller's mode and commanded velocity and the arm's pose
are each a channel per finger; `/<prefix>/sensor/<finger>/fingertip` draws the fingertip in
Foxglove's 3D panel, the 19 electrodes at their positions coloured by their change from the
finger's baseline. The server is the `foxglove-sdk` package's (the protocol is not
written here); Foxglove connects to ws://HOST:PORT, and deploy/foxglove/slipguard.json is a
layout that plots all of it. Rejected payloads are counted, never served.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import zenoh

from slipguard.constants import ELECTRODE_POSITIONS_MM, N_ELECTRODES
from slipguard.data.mcap import SCHEMA_ENCODING, json_schema, stream_keys
from slipguard.errors import UserError
from slipguard.extras import need
from slipguard.messages import BioTacFrame, MessageError, SensorBaseline, decode
from slipguard.tools.bus import add_tool_bus, tool_prefix, tool_session

DEFAULT_PORT = 8765  # Foxglove's own default for a WebSocket connection
FULL_SCALE_COUNTS = 300.0  # an electrode this far from its rest level is drawn full red
SPHERE_M = 0.0015  # drawn electrode diameter


def electrode_colors(change: np.ndarray) -> np.ndarray:
    """RGB (N, 3) of electrode changes from rest (counts): blue at rest to red at
    FULL_SCALE_COUNTS either way (contact lowers or raises an electrode's reading)."""
    level = np.clip(np.abs(np.asarray(change, float)) / FULL_SCALE_COUNTS, 0.0, 1.0)
    return np.stack([level, 0.2 * (1 - level), 1.0 - level], axis=1)


def fingertip_scene(frame_id: str, electrodes: list[int], rest: np.ndarray) -> Any:
    """A Foxglove SceneUpdate: the 19 electrodes at their positions on the fingertip (sensor
    frame, m), each coloured by its change from `rest` (electrode_colors)."""
    import foxglove.messages as fm

    rgb = electrode_colors(np.asarray(electrodes, float) - rest)
    size = fm.Vector3(x=SPHERE_M, y=SPHERE_M, z=SPHERE_M)
    upright = fm.Quaternion(x=0, y=0, z=0, w=1)
    at = ELECTRODE_POSITIONS_MM / 1e3
    spheres = [fm.SpherePrimitive(pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=z),
                                               orientation=upright),
                                  size=size, color=fm.Color(r=r, g=g, b=b, a=1.0))
               for (x, y, z), (r, g, b) in zip(at, rgb, strict=True)]  # fmt: skip
    return fm.SceneUpdate(entities=[fm.SceneEntity(id="electrodes", frame_id=frame_id,
                                                   spheres=spheres)])  # fmt: skip


class LiveView:
    """Bus samples in, Foxglove channels out (one per concrete key, made on its first sample)."""

    def __init__(self, prefix: str, context: Any = None) -> None:
        import foxglove

        self._foxglove, self._context = foxglove, context
        self.prefix = prefix
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.served: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._rest: dict[str, np.ndarray] = {}  # frame key -> electrodes at rest (baseline)

    def _channel(self, key: str, kind: type) -> Any:
        with self._lock:
            channel = self._channels.get(key)
            if channel is None:
                fg = self._foxglove
                schema = fg.Schema(name=kind.__name__, encoding=SCHEMA_ENCODING,
                                   data=json_schema(kind))  # fmt: skip
                channel = fg.Channel(f"/{key}", schema=schema, message_encoding="json",
                                     context=self._context,
                                     metadata={"zenoh_key": key})  # fmt: skip
                self._channels[key] = channel
            return channel

    def on_sample(self, sample: zenoh.Sample) -> None:
        """One bus sample: decoded by its key's type and logged on its channel."""
        from slipguard.bus.keys import message_type

        key = str(sample.key_expr)
        kind = message_type(key, self.prefix)
        if kind is None:
            return
        try:
            message = decode(kind, sample.payload.to_bytes())
        except MessageError:
            with self._lock:
                self.rejected[key] += 1
            return
        now = time.time_ns()
        self._channel(key, kind).log(msgspec.json.encode(message), log_time=now)
        with self._lock:
            self.served[key] += 1
        if isinstance(message, SensorBaseline):  # the finger's rest level, for the picture
            self._rest[key.rsplit("/", 1)[0] + "/frame"] = np.asarray(message.values[:N_ELECTRODES])
        elif isinstance(message, BioTacFrame):
            self._fingertip(key, message, now)

    def _fingertip(self, key: str, frame: BioTacFrame, now: int) -> None:
        rest = self._rest.setdefault(key, np.asarray(frame.electrodes, float))  # else: first
        topic = key.rsplit("/", 1)[0] + "/fingertip"
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                from foxglove.channels import SceneUpdateChannel

                channel = SceneUpdateChannel(f"/{topic}", context=self._context)
                self._channels[topic] = channel
        finger = key.rsplit("/", 2)[-2]
        channel.log(fingertip_scene(f"biotac_{finger}", frame.electrodes, rest), log_time=now)


def _plot(title: str, paths: list[str]) -> dict[str, Any]:
    return {"title": title, "paths": [{"value": v, "enabled": True, "timestampMethod":
            "receiveTime"} for v in paths], "showLegend": True, "isSynced": True,
            "xAxisVal": "timestamp", "followingViewWidth": 10}  # fmt: skip


def layout(prefix: str, finger: str, models: list[str]) -> dict[str, Any]:
    """A Foxglove layout of one finger's streams: electrodes, Pdc, Pac, Tdc/Tac, each model's
    p(slip) and class, the controller's commanded velocity and mode, the arm's tip."""
    from slipguard.bus.keys import Keys
    from slipguard.constants import N_ELECTRODES

    k = Keys(prefix)
    frame, cmd, arm = f"/{k.frame(finger)}", f"/{k.cmd(finger)}", f"/{k.arm_state()}"
    plots = {
        "Plot!electrodes": _plot("electrodes E1-E19 (counts)",
                                 [f"{frame}.electrodes[{i}]" for i in range(N_ELECTRODES)]),
        "Plot!pressure": _plot("Pdc, Pac[0] (counts)", [f"{frame}.pdc", f"{frame}.pac[0]"]),
        "Plot!temperature": _plot("Tdc, Tac (counts)", [f"{frame}.tdc", f"{frame}.tac"]),
        "Plot!slip": _plot("p(slip) and class per model",
                           [f"/{k.slip(finger, m)}.{f}" for m in models
                            for f in ("probability", "slip")]),
        "Plot!command": _plot("commanded velocity (m/s)",
                              [f"{cmd}.linear[{i}]" for i in range(3)]),
        "Plot!arm": _plot("fingertip position (m)", [f"{arm}.tip_position[{i}]" for i in range(3)]),
        "StateTransitions!mode": {"paths": [{"value": f"{cmd}.mode", "timestampMethod":
                                             "receiveTime"}], "isSynced": True},
        "RawMessages!frame": {"topicPath": frame, "diffEnabled": False, "expansion": "all"},
        "3D!fingertip": {"followTf": f"biotac_{finger}", "topics": {
            f"/{k.frame(finger).rsplit('/', 1)[0]}/fingertip": {"visible": True}},
            "cameraState": {"distance": 0.05, "perspective": True}},
    }  # fmt: skip
    ids = list(plots)

    def split(items: list[str], direction: str) -> Any:
        if len(items) == 1:
            return items[0]
        half = len(items) // 2
        return {"first": split(items[:half], "column"), "second": split(items[half:], "column"),
                "direction": direction, "splitPercentage": 100 * half / len(items)}  # fmt: skip

    return {"configById": plots, "globalVariables": {}, "userNodes": {},
            "layout": {"first": split(ids[:4], "column"), "second": split(ids[4:], "column"),
                       "direction": "row"}}  # fmt: skip


def serve(session: zenoh.Session, prefix: str, host: str, port: int, context: Any = None):
    """Start the Foxglove server and feed it every stream under `prefix`: (server, view)."""
    need("foxglove", "view", "slipguard view")
    import foxglove

    view = LiveView(prefix, context)
    kwargs = {"context": context} if context is not None else {}
    server = foxglove.start_server(name=f"slipguard {prefix}", host=host, port=port, **kwargs)
    for key in stream_keys(prefix):
        session.declare_subscriber(key, view.on_sample)
    return server, view


def _run_view(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: not a port")
    prefix = tool_prefix(args)
    if args.layout is not None:
        from slipguard.tools.demo import DETECTOR, PREDICTOR

        models = [m for m in (args.models or "").split(",") if m] or [PREDICTOR, DETECTOR]
        text = json.dumps(layout(prefix, args.finger, models), indent=2) + "\n"
        args.layout.write_text(text)
        print(f"view: layout of {prefix} finger {args.finger} ({', '.join(models)}) in "
              f"{args.layout}: import it in Foxglove (Layouts, Import from file)")  # fmt: skip
        return 0
    stop = threading.Event()
    with tool_session(args) as session:
        server, view = serve(session, prefix, args.host, args.port)
        print(f"view: Foxglove, open a connection to ws://{args.host}:{server.port} "
              f"(layout: deploy/foxglove/slipguard.json); Ctrl-C stops", flush=True)  # fmt: skip
        try:
            while not stop.wait(args.seconds or 3600):
                if args.seconds:
                    break
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()
    shown = ", ".join(f"{k.removeprefix(prefix + '/')} {n}" for k, n in sorted(view.served.items()))
    print(f"view: served {sum(view.served.values())} messages ({shown or 'none'}); rejected "
          f"{sum(view.rejected.values())}")  # fmt: skip
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard view`."""
    p = sub.add_parser(
        "view",
        help="the running stack live in Foxglove (a Foxglove WebSocket server)",
        description=" ".join(__doc__.split("\n\n", 1)[1].split()),
    )
    add_tool_bus(p)
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"WebSocket port (default {DEFAULT_PORT}; 0: a free one)")  # fmt: skip
    p.add_argument("--seconds", type=float, help="stop after this many seconds (default: Ctrl-C)")
    p.add_argument("--layout", type=Path, metavar="FILE.json",
                   help="write a Foxglove layout for --finger and --models and exit")  # fmt: skip
    p.add_argument("--finger", default="index", help="the layout's finger (default index)")
    p.add_argument("--models", help="the layout's models, comma-separated (default the demo's)")
    p.set_defaults(run=_run_view)
