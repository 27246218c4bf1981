"""deploy/compose without Docker: every service command is one the CLI accepts, configs are sound.

Docker cannot run here, so the compose file is read as data: each slipguard service must run
`python -m slipguard <service>` with options the real parser takes, as a zenoh client of the
router service; the JSON5 files must load in zenoh with multicast off, and a router and a
client built from them must really connect (on loopback, endpoints swapped for free ports).
"""

import re
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from slipguard import cli
from slipguard.bus import BusConfig, endpoint, free_ports, zenoh_config
from slipguard.stack.launcher import SLIPGUARD_STACK

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "deploy" / "compose"
SERVICES = [s.args[-1] for s in SLIPGUARD_STACK.service]  # sensor, predictor, controller, arm
CLIENT_IN_IMAGE = "/etc/slipguard/client.json5"
WAIT_S = 30.0


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((COMPOSE / "docker-compose.yml").read_text())


def json5(path: Path, key: str):
    conf = zenoh.Config.from_file(str(path))
    raw = conf.get_json(key)
    return yaml.safe_load(raw)  # JSON is YAML


def mounts(service: dict) -> dict[str, Path]:
    """Container path -> host path (resolved against the compose folder) of bind mounts."""
    out = {}
    for volume in service.get("volumes", []):
        host, container, *_ = volume.split(":")
        out[container] = (COMPOSE / host).resolve()
    return out


def default_of(value: str) -> str:
    """The default of a `${VAR:-default}` interpolation (the value itself if none)."""
    m = re.fullmatch(r".*\$\{ZENOH_VERSION:-([^}]+)\}", value)
    return m.group(1) if m else value


def interpolated(argv: list[str], **env: str) -> list[str]:
    """argv as compose runs it: `${VAR:-default}` replaced by env[VAR], else the default."""

    def one(m: re.Match) -> str:
        return env.get(m.group(1), m.group(2))

    return [re.sub(r"\$\{(\w+):-([^}]*)\}", one, a) for a in argv]


def test_the_stack_is_a_router_and_the_four_services(compose):
    assert set(compose["services"]) == {"router", *SERVICES}


@pytest.mark.parametrize("name", SERVICES)
def test_each_service_runs_its_slipguard_subcommand_as_a_client_of_the_router(compose, name):
    svc = compose["services"][name]
    command = svc["command"]
    assert command[:3] == ["python", "-m", "slipguard"]
    argv = interpolated(command[3:])
    assert argv[0] == name  # the compose name is the bus name and the DNS name
    assert argv[argv.index("--zenoh-config") + 1] == CLIENT_IN_IMAGE
    assert mounts(svc)[CLIENT_IN_IMAGE] == COMPOSE / "client.json5"
    assert svc["depends_on"] == {"router": {"condition": "service_started"}}
    args = cli.build_parser(argv).parse_args(argv)  # SystemExit on an unknown option
    assert callable(args.run)
    args.zenoh_config = COMPOSE / "client.json5"  # the file the container sees at that path
    bus = BusConfig.from_args(args)
    assert (bus.name, bus.mode, bus.prefix) == (name, "client", "slipguard/sim")
    rig2 = cli.build_parser(argv).parse_args(interpolated(command[3:], SLIPGUARD_RIG="rig2"))
    rig2.zenoh_config = args.zenoh_config
    assert BusConfig.from_args(rig2).prefix == "slipguard/rig2"  # two rigs never cross-talk
    conf = bus.zenoh()
    assert yaml.safe_load(conf.get_json("connect/endpoints")) == ["tcp/router:7447"]
    assert yaml.safe_load(conf.get_json("scouting/multicast/enabled")) is False


@pytest.mark.parametrize("name", SERVICES)
def test_each_service_has_a_healthcheck_that_asks_status_for_it_on_its_rig(compose, name):
    check = compose["services"][name]["healthcheck"]
    test = check["test"]
    assert test[:4] == ["CMD", "python", "-m", "slipguard"]
    argv = interpolated(test[4:])
    args = cli.build_parser(argv).parse_args(argv)
    assert args.command == "status" and args.expect == name and args.rig == "sim"
    assert str(args.zenoh_config) == CLIENT_IN_IMAGE
    assert test[test.index("--rig") + 1] == compose["services"][name]["command"][
        compose["services"][name]["command"].index("--rig") + 1]  # fmt: skip


def test_the_image_installs_the_dependencies_before_the_code_is_copied():
    """A code change rebuilds only the layers from `COPY shared` on."""
    text = (COMPOSE / "Dockerfile").read_text().replace("\\\n", " ")  # continued lines joined
    lines = [ln for ln in text.splitlines() if ln.startswith(("COPY", "RUN"))]
    deps = next(i for i, ln in enumerate(lines) if "pip install -r" in ln)
    code = next(i for i, ln in enumerate(lines) if ln.startswith("COPY shared"))
    final = next(i for i, ln in enumerate(lines) if "pip install --no-deps ." in ln)
    assert lines[deps - 1].startswith("COPY pyproject.toml") and deps < code < final


def test_the_predictor_serves_the_mounted_registry(compose):
    svc = compose["services"]["predictor"]
    argv = interpolated(svc["command"])
    registry = argv[argv.index("--registry") + 1]
    assert mounts(svc)[registry] == ROOT / "runs" / "models"
    args = cli.build_parser(argv[3:]).parse_args(argv[3:])
    assert str(args.registry) == registry


def test_the_router_runs_zenohd_on_router_json5_at_the_pinned_release(compose):
    router = compose["services"]["router"]
    image, tag = router["image"].split(":", 1)
    assert image == "eclipse/zenoh"
    config = router["command"][router["command"].index("-c") + 1]
    assert mounts(router)[config] == COMPOSE / "router.json5"
    assert "7447:7447/tcp" in router["ports"]
    pinned = default_of(tag)
    dockerfile = (COMPOSE / "Dockerfile").read_text()
    assert f"ARG ZENOH_VERSION={pinned}" in dockerfile  # the wheel in the image: same release
    for name in SERVICES:
        build = compose["services"][name]["build"]
        assert default_of(build["args"]["ZENOH_VERSION"]) == pinned


def test_the_image_builds_from_the_repository_root(compose):
    dockerfile = (COMPOSE / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim$", dockerfile, re.M)
    for name in SERVICES:
        build = compose["services"][name]["build"]
        context = (COMPOSE / build["context"]).resolve()
        assert (
            context == ROOT and (context / build["dockerfile"]).resolve() == COMPOSE / "Dockerfile"
        )
    for line in re.findall(r"^COPY (.+)$", dockerfile, re.M):
        *sources, _dest = line.split()
        for src in sources:
            assert (ROOT / src).exists(), f"COPY {src}: not in the repository"


def test_the_json5_configs_load_with_multicast_off_and_the_right_mode():
    router, client = COMPOSE / "router.json5", COMPOSE / "client.json5"
    assert json5(router, "mode") == "router"
    assert json5(router, "listen/endpoints") == ["tcp/[::]:7447"]
    assert json5(router, "scouting/multicast/enabled") is False
    assert json5(client, "mode") == "client"
    assert json5(client, "connect/endpoints") == ["tcp/router:7447"]
    assert json5(client, "listen/endpoints") == []
    assert json5(client, "scouting/multicast/enabled") is False


def test_every_shipped_zenoh_config_drops_messages_above_the_decoders_limit():
    from slipguard.bus.config import zenoh_config
    from slipguard.messages import MAX_PAYLOAD_BYTES

    files = sorted((ROOT / "deploy").glob("*/*.json5"))
    assert len(files) == 4
    for path in files:
        assert json5(path, "transport/link/rx/max_message_size") == MAX_PAYLOAD_BYTES, path
    built = zenoh_config()  # the default a service builds without a file
    assert yaml.safe_load(built.get_json("transport/link/rx/max_message_size")) == (
        MAX_PAYLOAD_BYTES
    )


def test_a_client_from_client_json5_reaches_a_router_from_router_json5():
    """The files' other settings (lease, retry, timeout, gossip) work in a real session."""
    (port,) = free_ports(1)
    ep = endpoint(port)
    router_conf = zenoh_config(file=COMPOSE / "router.json5", listen=[ep])
    client_conf = zenoh_config(file=COMPOSE / "client.json5", connect=[ep])
    with zenoh.open(router_conf) as router, zenoh.open(client_conf) as client:
        end = time.monotonic() + WAIT_S
        while str(router.zid()) not in {str(z) for z in client.info.routers_zid()}:
            assert time.monotonic() < end, "the client never saw the router"
            time.sleep(0.05)


def test_the_secure_override_gives_each_service_its_identity_and_the_router_the_acl(tmp_path):
    from slipguard.bus.secure import init_secure

    secure = yaml.safe_load((COMPOSE / "docker-compose.secure.yml").read_text())["services"]
    assert secure["router"]["command"] == ["-c", "/etc/slipguard/secure/router.json5"]
    for name in SERVICES:
        cmd = secure[name]["command"]
        assert cmd[cmd.index("--zenoh-config") + 1] == f"/etc/slipguard/secure/{name}.json5"
    at = "/etc/slipguard/secure"
    files = init_secure(tmp_path, "slipguard/sim", "tls/router:7447", listen="tls/[::]:7447",
                        seen_at=at)  # fmt: skip
    for name in ("router", *SERVICES):
        # exactly its config and the files that config names: no CA key, no other identity
        text = files[name].read_text()
        named = {f"{at}/{f.name}" for f in tmp_path.iterdir() if f"{at}/{f.name}" in text}
        mounted = _secure_mounts(secure[name]["volumes"], at)
        assert mounted == named | {f"{at}/{files[name].name}"}, name
        assert all((tmp_path / Path(target).name).is_file() for target in mounted)
    assert json5(files["router"], "listen/endpoints") == ["tls/[::]:7447"]
    assert json5(files["router"], "transport/auth/usrpwd/dictionary_file") == f"{at}/users.txt"
    assert json5(files["router"], "transport/link/tls/listen_certificate") == f"{at}/router.pem"
    assert json5(files["router"], "access_control/default_permission") == "deny"
    for name in SERVICES:
        assert json5(files[name], "connect/endpoints") == ["tls/router:7447"]
        assert json5(files[name], "transport/link/tls/connect_certificate") == f"{at}/{name}.pem"
        assert json5(files[name], "transport/auth/usrpwd/user") == name


def _secure_mounts(volumes: list[str], at: str) -> set[str]:
    """Container paths under `at` bound from ./secure/<same name> (read-only)."""
    out = set()
    for v in volumes:
        host, target, mode = v.split(":")
        if target.startswith(at):
            assert mode == "ro" and host == f"./secure/{Path(target).name}", v
            out.add(target)
    return out
