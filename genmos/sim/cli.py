"""``genmos sim``: simulated search trials against a GenMOS server.

Without ``--server`` a server is started in this process on a free loopback
port. Without ``--config`` the agent config is derived from the scene
(:mod:`genmos.sim.agent_config`). Trial k uses seed S + k. Prints one JSON
object per trial (stdout, and ``--json OUT`` as JSON lines) and a summary table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from genmos.errors import InvalidConfigError, InvalidInputError
from genmos.sim.agent_config import PRIORS, planner_types


def _positive(kind):
    """argparse type: a number of ``kind`` that must be > 0."""

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a {kind.__name__}: {text!r}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return v

    parse.__name__ = f"positive {kind.__name__}"
    return parse


def _rate(text: str) -> float:
    """argparse type: a probability in [0, 1]."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", required=True, type=Path, help="scene YAML (format version 1)")
    p.add_argument("--config", type=Path, default=None, help="agent config YAML (default: derived from the scene)")
    p.add_argument("--planner", choices=planner_types(), default="pouct")
    p.add_argument("--prior", choices=PRIORS, default=None,
                   help="default: occupancy; with --config: the config's own priors unless given")
    p.add_argument("--trials", type=_positive(int), default=1)
    p.add_argument("--seed", type=int, default=0, help="trial k uses seed S + k")
    p.add_argument("--server", default=None, help="address host:port of a running server (default: in-process)")
    p.add_argument("--json", type=Path, default=None, dest="json_out", help="write one JSON object per trial here")
    p.add_argument("--res", type=_positive(float), default=0.1, help="ground resolution of the derived config, m")
    p.add_argument("--octree-size", type=_positive(int), default=None, help="octree cells per side (default: cover the region)")
    p.add_argument("--planning-time", type=_positive(float), default=None, help="POUCT time per PlanAction, s")
    p.add_argument("--num-sims", type=_positive(int), default=None, help="POUCT simulations per PlanAction (overrides time)")
    p.add_argument("--max-steps", type=_positive(int), default=200, help="actions per trial at most")
    p.add_argument("--depth-cloud", action="store_true", help="send the depth camera's points with each observation")
    p.add_argument("--agent-true-positive", type=_rate, default=None,
                   help="the agent's detector true positive rate (default: the scene's agent_detector, else its true rate)")
    p.add_argument("--agent-false-positive", type=_rate, default=None,
                   help="the agent's detector false positive rate (default: the scene's agent_detector, else its true rate)")
    p.add_argument("--place", choices=("surface", "free"), default=None,
                   help="replace every object's placement with this one (default: the scene's)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no per-trial JSON on stdout")
    p.add_argument("--record", type=Path, default=None, metavar="DIR",
                   help="write one Rerun recording per trial into DIR, with the ground truth (in-process server)")


def planner_params(args) -> dict:
    out = {}
    if getattr(args, "planning_time", None) is not None:
        out["planning_time"] = args.planning_time
    if getattr(args, "num_sims", None) is not None:
        out["num_sims"] = args.num_sims
    return out


def run_trials(client, scene, spec, seeds, label: str, progress: bool = True, emit=None, wrap_step=None) -> list[dict]:
    """Run one trial per seed with a progress bar (stderr); ``emit(record)`` after each trial.
    ``wrap_step(robot_id, on_step)`` may wrap each trial's step callback (recording adds the truth)."""
    from tqdm import tqdm

    from genmos.sim.trial import run_trial

    records = []
    bar = tqdm(total=len(seeds), desc=label, unit="trial", disable=not progress, file=sys.stderr, leave=True)
    try:
        for k, seed in enumerate(seeds):
            def status(robot, *_args, seed=seed, **_kw):
                bar.set_postfix_str(refresh=False, s=f"seed {seed} found {len(robot.found)}/{len(scene.objects)} "
                                    f"moves {len(robot.trajectory) - 1} motion {robot.motion_time_s:.0f}s")

            robot_id = f"sim-{scene.name}-{spec.planner}-{spec.prior}-{seed}".replace(" ", "_")
            out = run_trial(client, scene, spec, seed=seed, trial=k, robot_id=robot_id,
                            on_step=status if wrap_step is None else wrap_step(robot_id, status))
            records.append(out.record)
            if emit is not None:
                emit(out.record)
            bar.update(1)
    finally:
        bar.close()
    return records


def run(args) -> int:
    from genmos.sim.scene import load_scene
    from genmos.sim.trial import TrialSpec, connect, format_table

    scene = load_scene(args.scene)
    if args.record is not None and args.server is not None:
        raise InvalidInputError("--record needs the in-process server (it adds the ground truth); to record "
                                "the searches on a running server, start it with `genmos serve --record DIR`")
    if args.config is not None and not args.config.is_file():
        raise InvalidConfigError(f"{args.config}: agent config file not found")
    # --prior replaces the priors of a --config file only when given; the record names the prior used
    prior = args.prior if args.prior is not None or args.config else "occupancy"
    spec = TrialSpec(planner=args.planner, prior=prior, res=args.res, octree_size=args.octree_size,
                     planner_params=planner_params(args), max_steps=args.max_steps, depth_cloud=args.depth_cloud,
                     config_yaml=args.config.read_text() if args.config else None,
                     agent_true_positive=args.agent_true_positive, agent_false_positive=args.agent_false_positive,
                     place=args.place)
    seeds = [args.seed + k for k in range(args.trials)]
    out_file = None
    if args.json_out:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        out_file = args.json_out.open("w")

    def emit(rec):
        line = json.dumps(rec)
        if out_file:
            out_file.write(line + "\n")
            out_file.flush()
        if not args.quiet:
            print(line, flush=True)

    try:
        label = f"{scene.name} {args.planner} {prior or 'config'}"
        if args.record is None:
            with connect(args.server) as (client, _address):
                records = run_trials(client, scene, spec, seeds, label, progress=not args.quiet, emit=emit)
        else:
            from genmos.record.sim import recording_connect, with_truth

            with recording_connect(args.record) as (client, _address, server):
                records = run_trials(client, scene, spec, seeds, label, progress=not args.quiet, emit=emit,
                                     wrap_step=lambda rid, step: with_truth(server, rid, step))
            print(f"recordings: {', '.join(str(p) for p in server.recorder.paths)}", file=sys.stderr)
    finally:
        if out_file:
            out_file.close()
    print(format_table([(label, records)]))
    return 0
