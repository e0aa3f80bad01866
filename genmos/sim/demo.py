"""``genmos demo``: one simulated search end to end over gRPC, a step log, and ``out/demo.png``.

Starts a server in this process (unless ``--server``), runs one trial on
``scenes/two-tables.yaml`` with POUCT and the occupancy prior, prints what
happens at every step, keeps the agent to ask it for its beliefs
(GetObjectBeliefs) and view graph (GetRobotBelief), and draws them with the
scene, the camera path and where each target was found. ``--record [DIR]``
also writes the search's Rerun recording, with the ground truth, to
``DIR/demo-<scene>.rrd`` (DIR defaults to ``out``; the file is replaced).
"""

from __future__ import annotations

import argparse
import contextlib
import math
from pathlib import Path

import numpy as np

from genmos.sim.agent_config import PRIORS, planner_types

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", type=Path, default=REPO / "scenes" / "two-tables.yaml")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--planner", choices=planner_types(), default="pouct")
    p.add_argument("--prior", choices=PRIORS, default="occupancy")
    p.add_argument("--server", default=None, help="address of a running server (default: in-process)")
    p.add_argument("--out", type=Path, default=Path("out") / "demo.png", help="picture to write")
    p.add_argument("--planning-time", type=float, default=None, help="POUCT time per PlanAction, s")
    p.add_argument("--num-sims", type=int, default=None, help="POUCT simulations per PlanAction")
    p.add_argument("--record", type=Path, nargs="?", const=Path("out"), default=None, metavar="DIR",
                   help="write the Rerun recording of the search into DIR (default out/; in-process server)")


def _yaw_pitch(quat) -> tuple[float, float]:
    from genmos.sim.geometry import quat_to_matrix

    f = quat_to_matrix(quat) @ [1.0, 0.0, 0.0]
    return math.degrees(math.atan2(f[1], f[0])), math.degrees(-math.atan2(f[2], math.hypot(f[0], f[1])))


def describe_step(robot, rec) -> str:
    """One readable log line for a loop step."""
    from genmos.client.types import MoveViewpoint

    a = rec.action
    last = robot.records[-1] if robot.records else None
    seen = ", ".join(last.detected) if last and last.detected else "nothing"
    t = f"motion {robot.motion_time_s:6.1f} s, plan {rec.plan_s:4.2f} s"
    if isinstance(a, MoveViewpoint):
        p = a.goal.position
        yaw, pitch = _yaw_pitch(a.goal.orientation)
        where = f"node {a.node_id:>2} at ({p[0]:5.2f}, {p[1]:5.2f}, {p[2]:4.2f}) yaw {yaw:4.0f} pitch {pitch:3.0f}"
        return f"step {rec.step:>3}  move  {where}  sees: {seen:<12} [{t}]"
    ids = ", ".join(a.object_ids)
    conf = ", ".join(rec.confirmed) or "none (wrong)"
    return (f"step {rec.step:>3}  FIND  {ids:<48} confirmed: {conf}  "
            f"({len(robot.found)}/{len(robot.scene.objects)} found) [{t}]")


def run(args) -> int:
    from genmos.sim.picture import draw_demo, snapshot_from_client
    from genmos.sim.scene import load_scene
    from genmos.sim.trial import TrialSpec, connect, run_trial

    scene = load_scene(args.scene)
    params = {}
    if args.planning_time is not None:
        params["planning_time"] = args.planning_time
    if args.num_sims is not None:
        params["num_sims"] = args.num_sims
    spec = TrialSpec(planner=args.planner, prior=args.prior, planner_params=params)
    robot_id = f"demo-{scene.name}"
    snapshots = []
    found_at: dict[str, int] = {}
    if args.record is not None and args.server is not None:
        from genmos.errors import InvalidInputError

        raise InvalidInputError("--record needs the in-process server; to record on a running server, "
                                "start it with `genmos serve --record DIR`")
    recording = []  # the recording in-process server, with --record

    @contextlib.contextmanager
    def connection():
        if args.record is None:
            with connect(args.server) as pair:
                yield pair
        else:
            from genmos.record.sim import recording_connect

            (args.record / f"{robot_id}.rrd").unlink(missing_ok=True)  # the demo's own file: replaced
            with recording_connect(args.record) as (c, address, server):
                recording.append(server)
                yield c, address

    with connection() as (client, address):
        print(f"GenMOS demo: scene {scene.name}, {args.planner.upper()} planner, {args.prior} prior, "
              f"seed {args.seed}, server {address}")

        previous: dict = {}

        def on_step(robot, rec):
            print(describe_step(robot, rec), flush=True)
            new = [oid for oid in rec.confirmed if oid not in found_at]
            for oid in new:
                found_at[oid] = rec.step
            if new and rec.step > 2:  # keep the belief just before the last find
                previous["snap"].title = f"after step {rec.step - 1}, just before finding {', '.join(new)}"
                previous["before_find"] = previous["snap"]
            snap = snapshot_from_client(client, robot_id, f"after step {rec.step}", np.array(robot.trajectory),
                                        np.array(robot.driven))
            if rec.step == 1:
                snap.title = "after step 1 (a Find)" if rec.confirmed else "after the first move"
                snapshots.append(snap)
            previous["snap"] = snap

        if recording:
            from genmos.record.sim import with_truth

            on_step = with_truth(recording[0], robot_id, on_step)
        out = run_trial(client, scene, spec, seed=args.seed, trial=0, robot_id=robot_id, on_step=on_step,
                        keep_agent=True)
        try:
            truth = ", ".join(f"{k} at ({v[0]:.2f}, {v[1]:.2f}, {v[2]:.2f})" for k, v in out.positions.items())
            print(f"targets: {truth}")
            final = snapshot_from_client(client, robot_id, f"end (step {out.record['steps']})",
                                         np.array(out.robot.trajectory), np.array(out.robot.driven))
        finally:
            client.delete_agent(robot_id)
    rec = out.record
    if "before_find" in previous:
        snapshots.append(previous["before_find"])
    snapshots.append(final)
    verdict = "SUCCESS" if rec["success"] else "not all found"
    summary = (f"GenMOS demo on {scene.name}: {args.planner.upper()}, {args.prior} prior - {verdict}: "
               f"found {len(rec['found'])}/{rec['num_objects']} in {rec['steps']} steps, "
               f"path {rec['path_length_m']:.1f} m, planning {rec['planning_time_s']:.1f} s, "
               f"total {rec['total_time_s']:.1f} s of {scene.budget_s:.0f} s")
    print(summary)
    path = draw_demo(args.out, scene, out.positions, snapshots, found_at, summary)
    print(f"picture: {path}")
    if recording:
        print(f"recording: {', '.join(str(p) for p in recording[0].recorder.paths)} "
              f"(open it with `genmos view FILE`)")
    return 0
