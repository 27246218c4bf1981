"""Who may speak: zenoh user/password authentication and a deny-by-default access control list
for one rig, made by `slipguard secure init` and used by `slipguard up --secure DIR`.

Every service and tool gets its own identity (user and random password). The router knows them
all (`users.txt`) and routes, from each, only what that identity may send (ingress):

| identity | may publish, declare queryables, reply | may query |
|---|---|---|
| sensor, predictor, controller, arm | `<prefix>/<itself>/**` | `*/health` (predictor: and |
| | | `sensor/*/baseline`) |
| driver (campaigns, `slipguard up`) | - | `*/trial`, `arm/stop`, `controller/trace`, `*/health` |
| operator (`slipguard models`) | - | `predictor/models[/*]`, `controller/trace`, `*/health` |
| monitor (`status`, `echo`) | - | `*/health` |

Everyone may subscribe to anything under the prefix and watch liveliness; a service declares
only its own liveliness token. So only the arm publishes arm state and trial results, only the
controller commands, only an operator swaps or rolls back, and a rogue `*/trial` queryable is
never routed a query. Links are mutual TLS under the lab's own CA (certs.py): identities are
checked by certificate and password, and nothing travels in the clear. Files holding
passwords or keys are written mode 0600. Routing is enforced by the
router only: peers of a mesh do not check each other, so `--secure` runs the router topology.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from pathlib import Path

from slipguard.bus.certs import Authority, write_pair
from slipguard.bus.keys import check_prefix, prefix_for
from slipguard.errors import UserError
from slipguard.messages import MAX_PAYLOAD_BYTES

SERVICES = ("sensor", "predictor", "controller", "arm")
TOOLS = ("driver", "operator", "monitor")
IDENTITIES = SERVICES + TOOLS
ROUTER_FILE, USERS_FILE = "router.json5", "users.txt"
LEASE = {"lease": 3000, "keep_alive": 4}  # as deploy/zenoh/*.json5: a hung node dropped in 3 s
ALL_MESSAGES = [
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
]  # fmt: skip
SERVICE_QUERIES = {"predictor": ["sensor/*/baseline"]}  # a restarted predictor asks for it
TOOL_QUERIES = {
    "driver": ["*/trial", "arm/stop", "controller/trace", "*/health"],
    "operator": ["predictor/models", "predictor/models/*", "controller/trace", "*/health"],
    "monitor": ["*/health"],
}


class SecureError(UserError, ValueError):
    """A secure directory that cannot be used (missing or unreadable files)."""


def _rule(rule_id: str, messages: list[str], keys: list[str], flow: str = "ingress") -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": keys}  # fmt: skip


def access_control(prefix: str) -> dict:
    """The router's `access_control` section for the rig under `prefix` (module docstring)."""
    check_prefix(prefix)
    p = prefix
    rules = [
        _rule("receive", ALL_MESSAGES, [f"{p}/**"], flow="egress"),
        _rule(
            "watch",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            [f"{p}/**"],
        ),  # fmt: skip
    ]
    policies = [{"id": "everyone", "rules": ["receive", "watch"], "subjects": list(IDENTITIES)}]
    for name in SERVICES:
        rules += [
            _rule(
                f"{name}-speaks",
                ["put", "delete", "declare_queryable", "reply"],
                [f"{p}/{name}/**"],
            ),  # fmt: skip
            _rule(f"{name}-alive", ["liveliness_token"], [f"{p}/alive/{name}"]),
            _rule(
                f"{name}-asks",
                ["query"],
                [f"{p}/*/health", *(f"{p}/{q}" for q in SERVICE_QUERIES.get(name, []))],
            ),  # fmt: skip
        ]
        policies.append({"id": name, "rules": [f"{name}-speaks", f"{name}-alive",
                                               f"{name}-asks"], "subjects": [name]})  # fmt: skip
    for name, queries in TOOL_QUERIES.items():
        rules.append(_rule(f"{name}-asks", ["query"], [f"{p}/{q}" for q in queries]))
        policies.append({"id": name, "rules": [f"{name}-asks"], "subjects": [name]})
    # both must match (zenoh ANDs the lists): the user name and the TLS certificate's name
    subjects = [{"id": name, "usernames": [name], "cert_common_names": [name]}
                for name in IDENTITIES]  # fmt: skip
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}  # fmt: skip


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)


def init_secure(
    out: Path,
    prefix: str,
    router: str = "tls/127.0.0.1:7447",
    *,
    listen: str | None = None,
    seen_at: str | None = None,
) -> dict[str, Path]:
    """Write the lab's CA, the router's config, certificate and users, and per identity a
    client config and certificate, to `out`.

    Links are TLS with client certificates (mutual): the router proves it is the lab's router,
    each identity its name (the certificate's common name, matched by the access control next
    to the user name), and passwords travel encrypted. The router config holds the ACL and
    where it listens (`listen`, default `router`); every file names the others under `seen_at`
    (default `out` itself; another path where the processes see the directory elsewhere, as in
    a container). `slipguard up --secure` puts its own endpoints over the files'.
    """
    if not router.startswith("tls/") or (listen is not None and not listen.startswith("tls/")):
        raise SecureError(f"the router endpoint must be tls/<host>:<port>, got {router!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    at = Path(seen_at) if seen_at else out.resolve()
    passwords = {name: secrets.token_urlsafe(24) for name in IDENTITIES}
    _write_private(out / USERS_FILE, "".join(f"{n}:{pw}\n" for n, pw in passwords.items()))
    ca = Authority()
    ca.write(out)
    host = router[len("tls/") :].rsplit(":", 1)[0]
    write_pair(out, "router", *ca.issue("router", [host, "localhost", "127.0.0.1", "router"]))
    rx = {"max_message_size": MAX_PAYLOAD_BYTES}
    router_tls = {"root_ca_certificate": str(at / "ca.pem"), "enable_mtls": True,
                  "listen_certificate": str(at / "router.pem"),
                  "listen_private_key": str(at / "router-key.pem")}  # fmt: skip
    router_conf = {
        "mode": "router",
        "listen": {"endpoints": [listen or router]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"rx": rx, "tls": router_tls, "tx": LEASE},
                      "auth": {"usrpwd": {"dictionary_file": str(at / USERS_FILE)}}},
        "access_control": access_control(prefix),
    }  # fmt: skip
    files = {"router": out / ROUTER_FILE}
    files["router"].write_text(json.dumps(router_conf, indent=2) + "\n")
    for name, pw in passwords.items():
        write_pair(out, name, *ca.issue(name))
        tls = {"root_ca_certificate": str(at / "ca.pem"), "enable_mtls": True,
               "connect_certificate": str(at / f"{name}.pem"),
               "connect_private_key": str(at / f"{name}-key.pem")}  # fmt: skip
        client = {
            "mode": "client",
            "connect": {"endpoints": [router]},
            "listen": {"endpoints": []},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"rx": rx, "tls": tls, "tx": LEASE},
                          "auth": {"usrpwd": {"user": name, "password": pw}}},
        }  # fmt: skip
        files[name] = out / f"{name}.json5"
        _write_private(files[name], json.dumps(client, indent=2) + "\n")
    return files


def identity_file(secure: Path, name: str) -> Path:
    """The client config of identity `name` in a `secure init` directory (SecureError if
    missing)."""
    path = Path(secure) / f"{name}.json5"
    if name not in IDENTITIES or not path.is_file():
        raise SecureError(
            f"{path}: no identity {name!r} here (make the directory with `slipguard secure init`;"
            f" identities: {', '.join(IDENTITIES)})"
        )
    return path


def router_file(secure: Path) -> Path:
    """The router config of a `secure init` directory (SecureError if missing)."""
    path = Path(secure) / ROUTER_FILE
    if not path.is_file():
        raise SecureError(f"{path}: missing (make the directory with `slipguard secure init`)")
    return path


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard secure init`."""
    parent = sub.add_parser(
        "secure",
        help="make the credentials and access control files of a lab's rig",
        description=__doc__.split("\n\n", 1)[1].split("\n\n")[0],
    )
    ssub = parent.add_subparsers(dest="secure_command", required=True, metavar="ACTION")
    p = ssub.add_parser(
        "init",
        help="write router.json5, users.txt and one client config per identity",
        description=(
            "Writes, to --out: the lab's CA (ca.pem, ca-key.pem), router.json5 (the "
            "deny-by-default access control list, the users' file, its TLS certificate), "
            "users.txt and per "
            f"identity ({', '.join(IDENTITIES)}) <identity>.json5 and its client certificate "
            "(keys and passwords mode 0600). Start the stack with "
            "`slipguard up --secure DIR`, or give each machine its file as --zenoh-config."
        ),
    )
    p.add_argument("--out", type=Path, required=True, help="directory to write")
    p.add_argument("--rig", default="sim", help="rig name; the prefix is slipguard/<rig>")
    p.add_argument("--prefix", help="key prefix (default slipguard/<rig>)")
    p.add_argument("--router", default="tls/127.0.0.1:7447", help="the endpoint clients dial")
    p.add_argument("--listen", help="the router's listen endpoint (default: --router)")
    p.add_argument(
        "--seen-at",
        help="this directory as the processes will see it (default: --out), e.g. "
        "/etc/slipguard/secure in a container",
    )
    p.set_defaults(run=_run_init)


def _run_init(args: argparse.Namespace) -> int:
    prefix = args.prefix or prefix_for(args.rig)
    files = init_secure(args.out, prefix, args.router, listen=args.listen, seen_at=args.seen_at)
    print(f"secure: {len(files) - 1} identities for {prefix} in {args.out} "
          f"(router {args.router}); start with: slipguard up --secure {args.out}")  # fmt: skip
    return 0
