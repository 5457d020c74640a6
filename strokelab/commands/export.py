"""strokelab export OUT --pattern K --format csv|json|yaml|mcap --rate 200 [--hit X,Y,Z] [--at T] [--space pose|joint] --out FILE."""
from pathlib import Path

from mocap.base import InputError

from ._args import (add_force, check_not_recording, option_fields, parse_vector, unsafe_joint_trajectory,
                    warn_long_patterns)

NAME = "export"
HELP = "sample a pattern (retargeted / synthesised for a hitting point) at the servo rate for a robot controller"
DESCRIPTION = (
    "Pose space (default): the paddle trajectory t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz (table frame) "
    "sampled at --rate, as CSV or JSON. Joint space (--space joint): the pattern replayed on the simulated "
    "humanoid arm (Lagrangian-network IK, time-scaled to the joint velocity limits) at --rate: CSV "
    "t_s,<joint>_rad,..., a trajectory_msgs/JointTrajectory YAML (--format yaml; ROS 2 layout, --ros 1 for "
    "ROS 1) or a ROS 2 MCAP file with that message on /joint_trajectory (--format mcap; ros2 bag play). "
    "Example: strokelab export OUT --hit -0.27,0.17,0.28 --space joint --format yaml --out stroke.yaml")
ORDER = 50


def add_arguments(p):
    p.add_argument("folder", type=Path, metavar="OUT", help="output folder holding patterns.json")
    p.add_argument("--pattern", type=int, default=None,
                   help="pattern index (0-based); omit with --hit to synthesise a stroke for the hitting point; "
                        "omit both for the representative pattern")
    p.add_argument("--format", choices=["csv", "json", "yaml", "mcap"], default="csv",
                   help="file format (default csv; yaml = ROS JointTrajectory, mcap = ROS 2 bag: joint space only)")
    p.add_argument("--space", choices=["pose", "joint"], default="pose",
                   help="paddle poses (default) or the arm's joint angles")
    p.add_argument("--ros", type=int, choices=[1, 2], default=2,
                   help="message layout of --format yaml: ROS 2 (default: stamp sec/nanosec) or ROS 1 (seq, secs/nsecs)")
    p.add_argument("--rate", type=float, default=200.0, help="servo rate, Hz (default 200 = 5 ms)")
    p.add_argument("--hit", type=str, default=None, metavar="X,Y,Z",
                   help="hitting point (m, table frame), e.g. --hit -0.27,0.17,0.28")
    p.add_argument("--at", type=float, default=None, metavar="T", help="hitting time after the stroke start (s)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE", help="file to write")
    add_force(p, "FILE")
    p.add_argument("--extrapolate", action="store_true",
                   help="joint space: play a request the patterns or the arm cannot meet instead of refusing it")


OPTION_FIELDS = {name: f"--{name}" for name in ("pattern", "hit", "at", "rate", "format")}
"""export()/embodied_stroke() arguments and the options they come from (for error messages)."""


def run(args) -> int:
    from patterns.export import export
    from patterns.patternset import PatternSet

    from ..outputs import check_output_file

    if not args.rate > 0:
        raise InputError(f"must be a positive rate in Hz, got {args.rate}", field="--rate")
    if args.space == "pose" and args.format in ("yaml", "mcap"):
        raise InputError(f"{args.format} carries a ROS JointTrajectory: use it with --space joint", field="--format")
    if args.space == "joint" and args.format == "json":
        raise InputError("joint space is written as csv, yaml or mcap", field="--format")
    if args.ros != 2 and args.format != "yaml":
        raise InputError("only --format yaml has a ROS 1 layout", field="--ros")
    check_not_recording(args.out.parent)
    check_output_file(args.out, args.force)
    ps = PatternSet.load(args.folder / "patterns.json")
    warn_long_patterns(ps)
    hit = None if args.hit is None else parse_vector(args.hit, 3, "--hit")
    with option_fields(OPTION_FIELDS):
        if args.space == "pose":
            path = export(ps, args.out, pattern=args.pattern, hit=hit, at=args.at, rate_hz=args.rate,
                          fmt=args.format)
        else:
            path = _export_joints(args, ps, hit)
    if not args.quiet:
        print(f"→ {path}")
    return 0


def _export_joints(args, ps, hit) -> Path:
    """The pattern mapped onto the arm (embodiment mapping, retimed under the joint limits), replayed, written
    in ``args.format``; refused (exit 2) when it would break the URDF's joint limits or touch the body."""
    from playback.robot import WRITERS, embodied_stroke, replay_embodied

    from ..progress import progress_bar

    mapped = embodied_stroke(ps, args.pattern, hit, args.at, rate_hz=args.rate, extrapolate=args.extrapolate)
    with progress_bar("replay", not args.quiet) as bar:
        rep = replay_embodied(mapped, rate_hz=args.rate, progress=bar)
    unsafe = unsafe_joint_trajectory(rep.metrics)
    if unsafe:
        raise InputError(f"the joint trajectory {unsafe}: not written", field="--pattern")
    options = {"ros": args.ros} if args.format == "yaml" else {}
    path = WRITERS[args.format](rep, args.out, commanded=True, **options)
    if not args.quiet:
        e = rep.embodiment
        print(f"joint trajectory retimed {e['time_scale']:.2f}x under the joint velocity and acceleration limits "
              f"(hit speed {e['hit_speed']:.2f} of {e['hit_speed_demonstrated']:.2f} m/s, hit at "
              f"{e['hit_time']:.3f} s)" + ("" if rep.feasible else "; NOT feasible: " + "; ".join(rep.reasons)))
    return path
