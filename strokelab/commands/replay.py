"""strokelab replay OUT [--pattern K] [--hit X,Y,Z --at T] [--video]."""
from pathlib import Path

from mocap.base import InputError

from ._args import add_force, check_not_recording, parse_vector, unsafe_joint_trajectory, warn_long_patterns

NAME = "replay"
HELP = "replay a learned pattern on the simulated humanoid arm (pybullet): replay.csv/json, joints, stills"
ORDER = 55
OUTPUTS = ("replay.csv", "replay.json", "joints.csv", "joint_trajectory.yaml", "replay_tracking.png",
           "replay_stills.png")


def add_arguments(p):
    p.add_argument("folder", type=Path, metavar="OUT", help="output folder holding patterns.json")
    p.add_argument("--pattern", type=int, default=None, help="pattern index (0-based; default the representative)")
    p.add_argument("--hit", type=str, default=None, metavar="X,Y,Z",
                   help="hitting point (m, table frame), e.g. --hit -0.27,0.17,0.28")
    p.add_argument("--at", type=float, default=None, metavar="T", help="hitting time after the stroke start (s)")
    p.add_argument("--weighting", choices=["full", "limits", "identity"], default="full",
                   help="IK weighting matrix (default full: joint limits + body collision)")
    p.add_argument("--rate", type=float, default=200.0, help="control rate, Hz (default 200)")
    p.add_argument("--video", action="store_true", help="also write replay.mp4 (TinyRenderer, slow)")
    add_force(p, "the replay outputs in OUT (replay.csv, replay.json, joints.csv, joint_trajectory.yaml, figures)")
    p.add_argument("--extrapolate", action="store_true",
                   help="play a request the patterns or the arm cannot meet (a hitting point outside the "
                        "demonstrated range, a hitting time too early) instead of refusing it")


def run(args) -> int:
    from mocap.base import atomic_path
    from patterns.patternset import PatternSet
    from playback.plots import plot_stills, plot_tracking
    from playback.robot import embodied_stroke, replay_embodied, write_joint_csv, write_joint_yaml, write_video

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    if args.at is not None and args.hit is None:
        raise InputError("--at needs --hit", field="at")
    path = args.folder / "patterns.json"
    if not path.is_file():
        raise InputError("file not found (run strokelab learn first)", file=path)
    check_not_recording(args.folder)
    check_output_folder(args.folder, args.force, OUTPUTS + (("replay.mp4",) if args.video else ()))
    ps = PatternSet.load(path)
    warn_long_patterns(ps)
    hit = None if args.hit is None else parse_vector(args.hit, 3, "--hit")
    mapped = embodied_stroke(ps, args.pattern, hit, args.at, rate_hz=args.rate, extrapolate=args.extrapolate)
    with progress_bar("replay", not args.quiet) as bar:
        rep = replay_embodied(mapped, weighting=args.weighting, rate_hz=args.rate, progress=bar)
    rep.save(args.folder)
    unsafe = unsafe_joint_trajectory(rep.metrics)
    if not unsafe:                       # a joint trajectory past the limits or through the body is never written
        write_joint_csv(rep, args.folder / "joints.csv", commanded=True)
        write_joint_yaml(rep, args.folder / "joint_trajectory.yaml")
    with progress_bar("figures", not args.quiet):
        for name, fig in (("replay_tracking.png", plot_tracking(rep)), ("replay_stills.png", plot_stills(rep))):
            with atomic_path(args.folder / name) as tmp:
                fig.savefig(tmp, format="png", dpi=110)
    if args.video:
        with progress_bar("video", not args.quiet):
            write_video(rep, args.folder / "replay.mp4")
    if not args.quiet:
        m, e = rep.metrics, rep.embodiment
        print(f"mapped onto the arm: amplitude {e['amplitude']:.2f} (shape deviation {e['shape_deviation_m'] * 1000:.1f} mm"
              f" / {e['shape_deviation_deg']:.1f}°), hit speed {e['hit_speed']:.2f} of {e['hit_speed_demonstrated']:.2f}"
              f" m/s, hit at {e['hit_time']:.3f} s" + (", mirrored" if e["mirrored"] else "")
              + (", blade turned over (forehand)" if e.get("blade_flipped") else ""))
        print(f"replayed {rep.t[-1] - rep.t[0]:.2f} s (time scale {rep.time_scale:.2f}): "
              f"RMSE {m['pos_rmse_m'] * 1000:.2f} mm / {m['rot_rmse_deg']:.2f}°, "
              f"{m['joint_limit_violations']} limit violations, {m['body_contacts']} body contacts "
              f"→ {args.folder}/replay.csv")
        print("feasible" if rep.feasible else "NOT feasible: " + "; ".join(rep.reasons))
        if unsafe:
            print(f"joints.csv / joint_trajectory.yaml not written: the trajectory {unsafe}")
    return 0
