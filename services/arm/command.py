"""`slipguard arm`: the arm service, pybullet (default) or a real arm behind ROS 2.

The backend is read from the stack config before anything heavy is imported: the ros2 backend
(real_service.py) runs without pybullet installed.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
from pathlib import Path

from slipguard.bus.service_main import add_service_parser, run_service, service_main, stack_config
from slipguard.extras import need


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard arm`."""
    p = add_service_parser(
        sub,
        "arm",
        help="run the arm as a service: the simulated PA-10 (pybullet), or a real arm (ros2)",
        description=_doc("slipguard.arm.service") + "\n\n" + _doc("slipguard.arm.real_service"),
    )
    p.set_defaults(run=_run)


def _doc(module: str) -> str:
    """A module's docstring after its first line, read without importing it (pybullet)."""
    source = Path(importlib.util.find_spec(module).origin).read_text()
    return (ast.get_docstring(ast.parse(source)) or "").split("\n\n", 1)[-1]


def _run(args: argparse.Namespace) -> int:
    config = stack_config(args, "arm")
    if config.arm.backend == "ros2":  # a real arm behind the ROS 2 bridge (real_service.py)
        from slipguard.arm.real_service import RealArmService

        return run_service(args, config, RealArmService)
    need("pybullet", "sim", "the simulated arm")
    from slipguard.arm.service import ArmService

    return run_service(args, config, ArmService)


if __name__ == "__main__":
    raise SystemExit(service_main(add_subcommand))
