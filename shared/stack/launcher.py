"""`slipguard up`: the stack on this machine as separate processes over Zenoh (docs/design.md §2-4).

The stack is data: a table of services (name, command, args), like a dora-rs dataflow, built in
or read from a TOML file. Two topologies, both on explicit endpoints with multicast off:

- peer mesh (default): every service listens on its own port and connects to every service
  listed before it, so each pair has exactly one link and whoever starts second dials; peers
  retry dialling every 0.1-1 s, so start order does not matter. A zenoh *peer* does not relay
  between two other peers, so a hub-and-spoke of peers would not work; a *client* connected to
  any one peer does see the whole mesh (that peer routes for its clients), so the printed
  endpoint is the first service's.
- `--router`: one zenoh router process (a Python session in router mode) and every service a
  client of it, the topology of deploy/compose and of a multi-machine lab.

The launcher waits until every liveliness token `<prefix>/alive/<name>` is seen (as long as
every process lives, naming the missing ones every 10 s; a busy machine may take 20 s to import
a service), relays each child's output prefixed by its name, and on SIGINT/SIGTERM sends
SIGINT to the children (router last), then SIGTERM and SIGKILL after a grace period.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import msgspec
import zenoh

from slipguard.bus.config import LOOPBACK, BusConfig, endpoint, free_ports
from slipguard.bus.keys import Keys, check_chunk, prefix_for
from slipguard.bus.running import forget_stack, record_stack
from slipguard.bus.secure import identity_file, router_file
from slipguard.config.stack import load_stack_config
from slipguard.errors import UserError

ROUTER_NAME = "router"
TAIL_LINES = 20  # output lines kept per child for error messages
KILL_WAIT_S = 2.0  # after SIGTERM, before SIGKILL
WAIT_REPORT_S = 10.0  # while waiting for readiness, a line this often naming who is missing
RESTARTS_MAX = 3  # a service that dies is restarted this often (per service) before the stack stops
CLIENT_CONNECT_TIMEOUT_MS = -1  # router plans: a service waits for its router without a limit


class StackError(UserError, ValueError):
    """A stack table that is missing, not TOML, or has a wrong field or name."""


class LaunchError(UserError, OSError):
    """The stack did not come up: a service exited early or its token never appeared."""


class ServiceSpec(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One row of the stack table: how to start a service.

    `command = "python"` means this interpreter. With `bus_args`, the bus options of
    slipguard.bus.add_bus_arguments (--name, --prefix, --mode, --listen, --connect) are appended.
    """

    name: str
    args: list[str] = msgspec.field(default_factory=list)
    command: str = "python"
    bus_args: bool = True
    env: dict[str, str] = msgspec.field(default_factory=dict)


class Stack(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The services of a stack, in start order."""

    service: list[ServiceSpec]

    def __post_init__(self) -> None:
        if not self.service:
            raise ValueError("a stack needs at least one [[service]]")
        names = [check_chunk("service name", s.name) for s in self.service]
        if dup := sorted({n for n in names if names.count(n) > 1}):
            raise ValueError(f"service names must be unique: {', '.join(dup)}")
        if ROUTER_NAME in names:
            raise ValueError(f"'{ROUTER_NAME}' is reserved for the launcher's router")


def _svc(name: str, *args: str) -> ServiceSpec:
    return ServiceSpec(name=name, args=list(args))


# The slipguard stack (docs/design.md §2): each service's CLI must take the bus options.
SLIPGUARD_STACK = Stack(
    [_svc(n, "-m", "slipguard", n) for n in ("sensor", "predictor", "controller", "arm")]
)
# A demo stack of heartbeat services (10 Hz frames): checks the plumbing end to end.
HEARTBEAT_STACK = Stack(
    [_svc(f"hb{i}", "-m", "slipguard.testing.heartbeat", "--rate", "10") for i in (1, 2, 3)]
)
BUILTIN_STACKS = {"slipguard": SLIPGUARD_STACK, "heartbeat": HEARTBEAT_STACK}


def slipguard_stack(
    config: Path | None = None, clock: str | None = None, registry: Path | None = None
) -> Stack:
    """The slipguard stack with a stack config file, clock and model registry passed on."""
    common = ["--config", str(config)] if config else []
    common += ["--clock", clock] if clock else []
    rows = []
    for s in SLIPGUARD_STACK.service:
        extra = ["--registry", str(registry)] if registry and s.name == "predictor" else []
        rows.append(msgspec.structs.replace(s, args=[*s.args, *common, *extra]))
    return Stack(rows)


def load_stack(spec: str | Path) -> Stack:
    """A built-in stack by name, or a TOML file of `[[service]]` tables."""
    if str(spec) in BUILTIN_STACKS:
        return BUILTIN_STACKS[str(spec)]
    path = Path(spec)
    try:
        return msgspec.toml.decode(path.read_bytes(), type=Stack)
    except FileNotFoundError:
        known = ", ".join(BUILTIN_STACKS)
        raise StackError(f"stack {spec}: no such file (built-in stacks: {known})") from None
    except (msgspec.DecodeError, msgspec.ValidationError) as err:
        raise StackError(f"stack {path}: {err}") from None


@dataclass(frozen=True)
class Node:
    """A service to start, with its bus placement."""

    spec: ServiceSpec
    bus: BusConfig

    @property
    def argv(self) -> list[str]:
        """The command line of the child process."""
        exe = sys.executable if self.spec.command == "python" else self.spec.command
        return [exe, *self.spec.args, *(self.bus.to_args() if self.spec.bus_args else [])]


@dataclass(frozen=True)
class Plan:
    """Processes to start (router first if any) and the endpoint a plain client connects to."""

    nodes: list[Node]
    endpoint: str
    prefix: str
    router: bool
    secure: Path | None = None  # a `slipguard secure init` directory: identities and ACL

    def watcher(self) -> BusConfig:
        """The launcher's own session: a non-listening peer dialling every listener (as the
        driver identity on a secure stack)."""
        dials = tuple(e for n in self.nodes for e in (n.bus.listen or ()))
        file = identity_file(self.secure, "driver") if self.secure else None
        return BusConfig(name="launcher", prefix=self.prefix, mode="peer", listen=(),
                         connect=dials, config_file=file)  # fmt: skip


def plan_stack(
    stack: Stack,
    *,
    prefix: str,
    router: bool = False,
    host: str = LOOPBACK,
    base_port: int | None = None,
    secure: Path | None = None,
) -> Plan:
    """Place the stack's services on ports: a peer mesh, or clients of one router. With
    `secure` (a `slipguard secure init` directory) the router enforces its access control and
    every service connects as its own identity; a secure stack is always a router's."""
    router = router or secure is not None
    n = len(stack.service) if not router else 1
    ports = list(range(base_port, base_port + n)) if base_port else free_ports(n, host)
    dial = LOOPBACK if host in ("0.0.0.0", "[::]") else host
    proto = "tls" if secure else "tcp"  # a secure stack's links are mutual TLS
    listen = [endpoint(p, host, proto) for p in ports]
    dials = [endpoint(p, dial, proto) for p in ports]

    def bus(name: str, **where: object) -> BusConfig:
        return BusConfig(name=name, prefix=prefix, **where)

    if router:
        hub = ServiceSpec(name=ROUTER_NAME, args=["-m", "slipguard.bus.router"])
        hub_file = router_file(secure) if secure else None
        nodes = [Node(hub, bus(ROUTER_NAME, mode="router", listen=(listen[0],),
                               config_file=hub_file))]  # fmt: skip
        for s in stack.service:  # the router may still be starting: clients wait for it
            client = bus(s.name, mode="client", listen=(), connect=(dials[0],),
                         connect_timeout_ms=CLIENT_CONNECT_TIMEOUT_MS,
                         config_file=identity_file(secure, s.name) if secure else None)  # fmt: skip
            nodes.append(Node(s, client))
        return Plan(nodes, dials[0], prefix, router=True, secure=secure)
    nodes = [
        Node(s, bus(s.name, listen=(listen[i],), connect=tuple(dials[:i])))
        for i, s in enumerate(stack.service)
    ]
    return Plan(nodes, dials[0], prefix, router=False)


def _die_with_parent() -> None:
    """Child pre-exec (Linux): get SIGTERM if the launcher dies, so no service is orphaned."""
    if _LIBC is not None:
        _LIBC.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


_LIBC = ctypes.CDLL(None) if sys.platform.startswith("linux") else None


class Launcher:
    """Starts a plan's processes, waits for their tokens, supervises and stops them."""

    def __init__(
        self,
        plan: Plan,
        *,
        out: TextIO | None = None,
        grace_s: float = 5.0,
        restarts: int = RESTARTS_MAX,
    ) -> None:
        self.plan = plan
        self.restarts_max = restarts  # per service, after the stack was ready
        self.restarts: dict[str, int] = {}
        self.out = out or sys.stdout
        self.grace_s = grace_s
        self.procs: dict[str, subprocess.Popen] = {}
        self.tails: dict[str, deque[str]] = {}
        self._readers: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._events: queue.Queue[tuple[str, bool]] = queue.Queue()
        self.stop_requested = False  # plain flag, set from the signal handler
        self.started = time.monotonic()
        self.codes: dict[str, int] = {}  # exit code of each process, once stopped

    def say(self, text: str) -> None:
        """One line of the launcher's own output."""
        with self._lock:
            print(f"slipguard up: {text}", file=self.out, flush=True)

    def start(self) -> None:
        """Start every process (router first); then relay their output."""
        self.started = time.monotonic()
        for node in self.plan.nodes:
            self._spawn(node)
        for name, proc in self.procs.items():  # threads only after every fork
            self._follow(name, proc)

    def _spawn(self, node: Node) -> subprocess.Popen:
        name = node.spec.name
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **node.spec.env}
        try:
            proc = subprocess.Popen(
                node.argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                env=env,
                text=True,
                errors="replace",
                process_group=0,  # the terminal's Ctrl-C reaches the launcher only
                preexec_fn=_die_with_parent,
            )
        except OSError as err:
            raise LaunchError(f"cannot start {name} ({node.argv[0]}): {err}") from None
        self.procs[name] = proc
        self.tails.setdefault(name, deque(maxlen=TAIL_LINES))
        where = ", ".join(node.bus.listen or ()) or "-> " + ", ".join(node.bus.connect)
        self.say(f"started {name} pid {proc.pid} ({node.bus.mode}, {where})")
        return proc

    def _follow(self, name: str, proc: subprocess.Popen) -> None:
        t = threading.Thread(target=self._relay, args=(name, proc), daemon=True)
        t.start()
        self._readers.append(t)

    def _relay(self, name: str, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.tails[name].append(line.rstrip())
            with self._lock:
                print(f"[{name}] {line}", end="", file=self.out, flush=True)

    def _exited(self) -> tuple[str, int] | None:
        for name, proc in self.procs.items():
            if (rc := proc.poll()) is not None:
                return name, rc
        return None

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            name = Keys(self.plan.prefix).service_of_alive(str(sample.key_expr))
        except ValueError:
            return
        self._events.put((name, sample.kind == zenoh.SampleKind.PUT))

    def watch(self, session: zenoh.Session) -> zenoh.Subscriber:
        """Subscribe to the liveliness of every service under the prefix (with history)."""
        key = Keys(self.plan.prefix).alive()
        return session.liveliness().declare_subscriber(key, self._on_alive, history=True)

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        """Block until every token is seen (True) or a stop is asked (False); LaunchError if a
        process exits first or `timeout_s` passes (None: no limit while every process lives;
        a line every WAIT_REPORT_S names the services still missing)."""
        expected = {n.spec.name for n in self.plan.nodes}
        seen: set[str] = set()
        start = self.started
        report = start + WAIT_REPORT_S
        while seen != expected:
            if self.stop_requested:
                return False
            if exited := self._exited():
                name, rc = exited
                last = self.tails[name][-1] if self.tails[name] else "no output"
                raise LaunchError(f"{name} exited with code {rc} before it was ready: {last}")
            now = time.monotonic()
            missing = ", ".join(sorted(expected - seen))
            if timeout_s is not None and now - start > timeout_s:
                raise LaunchError(
                    f"not ready after {timeout_s:g} s: no liveliness token from {missing} "
                    f"(expected under {self.plan.prefix}/alive/)"
                )
            if now > report:
                self.say(f"waiting for {missing} ({now - start:.0f} s; still starting)")
                report = now + WAIT_REPORT_S
            try:
                name, alive = self._events.get(timeout=0.1)
            except queue.Empty:
                continue
            if name in expected:
                (seen.add if alive else seen.discard)(name)
        self.say(f"ready: {', '.join(sorted(seen))} alive after {time.monotonic() - start:.1f} s")
        return True

    def supervise(self) -> int | None:
        """Until a stop is asked (None) or a child exits once more than it may be restarted
        (its exit code); a service that dies (a non-zero code or a signal) is restarted (the
        router never: every link goes through it), at most `restarts_max` times. One that exits
        0 was stopped on purpose (SIGTERM, its own end) and stops the stack. Reports token loss
        and return."""
        while not self.stop_requested:
            if exited := self._exited():
                name, rc = exited
                done = self.restarts.get(name, 0)
                if rc == 0:
                    self.say(f"{name} stopped (code 0: a deliberate stop); stopping the stack")
                    return rc
                if name == ROUTER_NAME and self.plan.router or done >= self.restarts_max:
                    self.say(f"{name} exited with code {rc}; stopping the stack")
                    return rc
                self.restarts[name] = done + 1
                self.say(f"{name} exited with code {rc}; restarting it "
                         f"({done + 1} of {self.restarts_max})")  # fmt: skip
                node = next(n for n in self.plan.nodes if n.spec.name == name)
                self._follow(name, self._spawn(node))
                continue
            try:
                name, alive = self._events.get(timeout=0.1)
            except queue.Empty:
                continue
            self.say(f"{name} {'is back' if alive else 'lost its liveliness token'}")
        return None

    def stop(self) -> dict[str, int]:
        """SIGINT the services (reverse start order), then the router; SIGTERM/SIGKILL laggards."""
        names = [n.spec.name for n in self.plan.nodes]
        routers = [n for n in names if self.plan.router and n == ROUTER_NAME]
        services = [n for n in reversed(names) if n not in routers]
        for group in (services, routers):
            self._stop_group([self.procs[n] for n in group if n in self.procs])
        for t in self._readers:
            t.join(timeout=1.0)
        self.codes = {n: p.returncode for n, p in self.procs.items()}
        return self.codes

    def _stop_group(self, procs: list[subprocess.Popen]) -> None:
        for sig, wait_s in ((signal.SIGINT, self.grace_s), (signal.SIGTERM, KILL_WAIT_S)):
            live = [p for p in procs if p.poll() is None]
            for p in live:
                p.send_signal(sig)
            deadline = time.monotonic() + wait_s
            for p in live:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=max(deadline - time.monotonic(), 0.0))
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def refuse_taken_ports(plan: Plan) -> None:
    """LaunchError when something already listens where the plan would listen: another stack
    (its live services on this prefix named), or another program. Checked for explicit ports
    (`--base-port`); free ports are free by construction."""
    for node in plan.nodes:
        for ep in node.bus.listen or ():
            proto, _, address = ep.partition("/")
            host, _, port = address.rpartition(":")
            dial = LOOPBACK if host in ("0.0.0.0", "[::]") else host.strip("[]")
            with contextlib.closing(socket.socket(socket.AF_INET6 if ":" in dial else
                                                  socket.AF_INET)) as s:  # fmt: skip
                s.settimeout(1.0)
                if s.connect_ex((dial, int(port))) != 0:
                    continue
            live = _live_services(f"{proto}/{dial}:{port}", plan.prefix) if proto == "tcp" else []
            if live:
                raise LaunchError(
                    f"{', '.join(live)} already live on {plan.prefix} at {ep}: another stack "
                    "runs there; stop it, or start this one with another --rig or --base-port"
                )
            raise LaunchError(f"{ep} is taken by another program; choose another --base-port")


def _live_services(ep: str, prefix: str) -> list[str]:
    """The services whose liveliness tokens a zenoh node at `ep` knows under `prefix`."""
    keys = Keys(prefix)
    conf = BusConfig(name="launcher", prefix=prefix, mode="client", listen=(), connect=(ep,),
                     connect_timeout_ms=2000).zenoh()  # fmt: skip
    try:
        with zenoh.open(conf) as session:
            replies = session.liveliness().get(keys.alive(), timeout=2.0)
            return sorted({keys.service_of_alive(str(r.ok.key_expr)) for r in replies if r.ok})
    except zenoh.ZError:
        return []  # not a zenoh node (or not one that takes clients)


def run_stack(launcher: Launcher, timeout_s: float | None = None) -> int:
    """Start, wait until ready, supervise, stop; exit code 0 when every child stopped cleanly."""
    plan = launcher.plan

    def on_signal(_signum: int, _frame: object) -> None:
        launcher.stop_requested = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    child_rc = None
    try:
        launcher.start()
        with zenoh.open(launcher_config(plan)) as session:
            sub = launcher.watch(session)
            if launcher.wait_ready(timeout_s):
                record_stack(plan.prefix, plan.endpoint)  # the tools find it (bus/running.py)
                launcher.say(f"endpoint {plan.endpoint}")
                launcher.say(
                    f"connect with: slipguard status (finds this stack; elsewhere --connect "
                    f"{plan.endpoint}; any zenoh client: mode client, connect "
                    f"{plan.endpoint}); Ctrl-C stops"
                )
                child_rc = launcher.supervise()
            sub.undeclare()
    finally:
        forget_stack(plan.prefix)
        codes = launcher.stop()
        for s, h in previous.items():
            signal.signal(s, h)
        launcher.say("stopped: " + ", ".join(f"{n} {rc}" for n, rc in codes.items()))
    bad = [n for n, rc in codes.items() if rc != 0]
    return 1 if bad or (child_rc not in (None, 0)) else 0


def launcher_config(plan: Plan) -> zenoh.Config:
    """The launcher's zenoh config: a peer that listens nowhere and dials every listener."""
    return plan.watcher().zenoh()


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard up`."""
    p = sub.add_parser(
        "up",
        help="start the stack on this machine as separate processes over zenoh",
        description=(
            "Starts every service of a stack table as its own process on explicit loopback "
            "endpoints (multicast off): a peer mesh, or with --router one zenoh router and the "
            "services as its clients. Waits for every liveliness token, prints the endpoint a "
            "zenoh client can connect to, relays the services' output, restarts a service that "
            "dies (--restarts times) and stops them all on Ctrl-C (SIGINT, then "
            "SIGTERM/SIGKILL after --grace seconds)."
        ),
    )
    p.add_argument(
        "--stack",
        default="slipguard",
        help=f"built-in stack ({', '.join(BUILTIN_STACKS)}) or a TOML file of [[service]] "
        "tables with name, args, command, bus_args, env (default slipguard)",
    )
    p.add_argument("--router", action="store_true", help="one router, services as its clients")
    p.add_argument(
        "--secure",
        type=Path,
        metavar="DIR",
        help="a `slipguard secure init` directory: the router enforces its access control and "
        "each service connects as its own identity (implies --router)",
    )
    p.add_argument("--config", type=Path, help="slipguard stack: stack config file (TOML)")
    p.add_argument("--clock", choices=("lockstep", "realtime"), help="slipguard stack: clock")
    p.add_argument("--registry", type=Path, help="slipguard stack: the predictor's model registry")
    p.add_argument("--only", help="comma-separated subset of the stack's services to start")
    p.add_argument("--rig", default="sim", help="rig name; the prefix is slipguard/<rig>")
    p.add_argument("--prefix", help="key prefix (default slipguard/<rig>)")
    p.add_argument("--host", default=LOOPBACK, help="address to listen on (default 127.0.0.1)")
    p.add_argument("--base-port", type=int, help="first port to use (default: free ports)")
    p.add_argument(
        "--timeout",
        type=float,
        help="seconds to wait for the tokens (default: as long as every service process lives)",
    )
    p.add_argument("--grace", type=float, default=5.0, help="seconds from SIGINT to SIGTERM")
    p.add_argument(
        "--restarts",
        type=int,
        default=RESTARTS_MAX,
        help="times a service that dies is restarted before the stack stops (default "
        f"{RESTARTS_MAX}; 0: the first death stops the stack; the router is never restarted)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the command lines and exit")
    p.set_defaults(run=_run_up)


def _select(stack: Stack, only: str | None) -> Stack:
    if not only:
        return stack
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    names = [s.name for s in stack.service]
    if unknown := [w for w in wanted if w not in names]:
        raise StackError(f"--only {', '.join(unknown)}: not in the stack ({', '.join(names)})")
    return Stack([s for s in stack.service if s.name in wanted])


def _run_up(args: argparse.Namespace) -> int:
    stack = load_stack(args.stack)
    if args.stack == "slipguard":
        load_stack_config(args.config)  # a wrong key: one line now, not from every child
        stack = slipguard_stack(args.config, args.clock, args.registry)
    stack = _select(stack, args.only)
    prefix = args.prefix or prefix_for(args.rig)
    plan = plan_stack(stack, prefix=prefix, router=args.router, host=args.host,
                      base_port=args.base_port, secure=args.secure)  # fmt: skip
    topology = "router + clients" if plan.router else "peer mesh"
    if plan.secure:
        topology += f", access control and identities of {plan.secure}"
    if args.dry_run:
        for node in plan.nodes:
            print(" ".join(node.argv))
        return 0
    if args.base_port:
        refuse_taken_ports(plan)
    launcher = Launcher(plan, grace_s=args.grace, restarts=args.restarts)
    launcher.say(f"{len(stack.service)} services, {topology}, prefix {prefix}")
    return run_stack(launcher, args.timeout)
