"""strokelab export OUT --pattern K --format csv|json|yaml --rate 200 [--hit X,Y,Z] [--at T] [--space pose|joint] --out FILE."""
from pathlib import Path

from mocap.base import InputError

from ._args import parse_vector

NAME = "export"
HELP = "sample a pattern (retargeted / synthesised for a hitting point) at the servo rate for a robot controller"
DESCRIPTION = (
    "Pose space (default): the paddle trajectory t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz (table frame) "
    "sampled at --rate, as CSV or JSON. Joint space (--space joint): the pattern replayed on the simulated "
    "humanoid arm (Lagrangian-network IK, time-scaled to the joint velocity limits), q1..q7 at --rate as CSV, "
    "or as a ROS trajectory_msgs/JointTrajectory YAML (--format yaml) with the URDF's joint names.")
ORDER = 50


def add_arguments(p):
    p.add_argument("folder", type=Path, metavar="OUT", help="output folder holding patterns.json")
    p.add_argument("--pattern", type=int, default=None,
                   help="pattern index (0-based); omit with --hit to synthesise a stroke for the hitting point; "
                        "omit both for the representative pattern")
    p.add_argument("--format", choices=["csv", "json", "yaml"], default="csv",
                   help="file format (default csv; yaml = ROS JointTrajectory, joint space only)")
    p.add_argument("--space", choices=["pose", "joint"], default="pose",
                   help="paddle poses (default) or the arm's joint angles")
    p.add_argument("--rate", type=float, default=200.0, help="servo rate, Hz (default 200 = 5 ms)")
    p.add_argument("--hit", type=str, default=None,
                   help="hitting point X,Y,Z (m, table frame); write --hit=X,Y,Z when X is negative")
    p.add_argument("--at", type=float, default=None, help="hitting time after the stroke start (s)")
    p.add_argument("--out", type=Path, required=True, help="file to write")
    p.add_argument("--extrapolate", action="store_true",
                   help="joint space: play a request the patterns or the arm cannot meet instead of refusing it")


def run(args) -> int:
    from patterns.export import export
    from patterns.patternset import PatternSet

    if not args.rate > 0:
        raise InputError(f"must be a positive rate in Hz, got {args.rate}", field="--rate")
    if args.space == "pose" and args.format == "yaml":
        raise InputError("yaml is the ROS JointTrajectory format: use it with --space joint", field="--format")
    if args.space == "joint" and args.format == "json":
        raise InputError("joint space is written as csv or yaml", field="--format")
    ps = PatternSet.load(args.folder / "patterns.json")
    hit = None if args.hit is None else parse_vector(args.hit, 3, "--hit")
    if args.space == "pose":
        path = export(ps, args.out, pattern=args.pattern, hit=hit, at=args.at, rate_hz=args.rate, fmt=args.format)
    else:
        from playback.robot import embodied_stroke, replay_embodied, write_joint_csv, write_joint_yaml

        mapped = embodied_stroke(ps, args.pattern, hit, args.at, rate_hz=args.rate, extrapolate=args.extrapolate)
        rep = replay_embodied(mapped, rate_hz=args.rate)
        if rep.metrics["joint_limit_violations"]:
            raise InputError(f"the joint trajectory would break the URDF's joint limits "
                             f"({rep.metrics['joint_limit_violations']} samples): not written", field="--pattern")
        writer = write_joint_yaml if args.format == "yaml" else write_joint_csv
        path = writer(rep, args.out, commanded=True)
        if not args.quiet:
            e = rep.embodiment
            print(f"joint trajectory retimed {e['time_scale']:.2f}x under the joint velocity and acceleration limits "
                  f"(hit speed {e['hit_speed']:.2f} of {e['hit_speed_demonstrated']:.2f} m/s, hit at "
                  f"{e['hit_time']:.3f} s)" + ("" if rep.feasible else "; NOT feasible: " + "; ".join(rep.reasons)))
    if not args.quiet:
        print(f"→ {path}")
    return 0
