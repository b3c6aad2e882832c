"""``dcreact info``: where the package's files are and what the robot model holds."""

from __future__ import annotations

import argparse
import json

import numpy as np

from dcreact_ros.core.model import RobotModel
from dcreact_ros.resources import config_path, urdf_path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("info", help="show the URDF, the config file and the robot model's limits")
    parser.add_argument("--q", help="also print M(q), g(q) and the flange pose at Q1,...,Q7 [rad]")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument(
        "--write-config",
        metavar="FILE",
        help="write the default parameter file generated from the node schemas (config/dcreact.yaml) to FILE "
        "('-' = standard output) and exit",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dcreact_ros.cli.main import CliError

    if args.write_config:
        from dcreact_ros.nodes.schemas import node_schemas
        from dcreact_ros.schema import defaults_yaml

        text = defaults_yaml(node_schemas())
        if args.write_config == "-":
            print(text, end="")
        else:
            with open(args.write_config, "w") as handle:
                handle.write(text)
        return 0
    model = RobotModel.from_urdf(urdf_path())
    info: dict[str, object] = {
        "urdf": str(urdf_path()),
        "config": str(config_path()),
        "joints": list(model.joint_names),
        "position_lower_rad": model.position_lower.tolist(),
        "position_upper_rad": model.position_upper.tolist(),
        "velocity_limit_rad_s": model.velocity_limit.tolist(),
        "effort_limit_nm": model.effort_limit.tolist(),
    }
    if args.q:
        try:
            q = model.check_vector([float(v) for v in args.q.split(",")], "--q")
        except ValueError as exc:
            raise CliError(str(exc)) from exc
        rotation, position = model.frame_pose(q)
        info["q"] = q.tolist()
        info["flange_position_m"] = position.tolist()
        info["flange_rotation"] = rotation.tolist()
        info["gravity_nm"] = model.gravity(q).tolist()
        info["mass_matrix"] = model.mass_matrix(q).tolist()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    with np.printoptions(precision=4, suppress=True, linewidth=120):
        for key, value in info.items():
            print(f"{key}: {np.array(value) if isinstance(value, list) and key != 'joints' else value}")
    return 0
