"""strokelab simulate: write a simulated recording (strokes against a pitching machine)."""
from __future__ import annotations

from pathlib import Path

from ._args import add_force

NAME = "simulate"
HELP = "simulate a session of strokes and write it as a v1 recording"
DESCRIPTION = ("Simulate a right-handed player's strokes against a pitching machine with the paddle rig "
               "(IMU + IR markers seen by the rig's cameras) and write a v1 recording folder with exact "
               "ground truth (truth.csv, truth_strokes.csv). The same seed gives byte-identical files.")
ORDER = 20


def add_arguments(parser) -> None:
    parser.add_argument("out", type=Path, metavar="OUT", help="recording folder to create")
    parser.add_argument("--strokes", type=int, default=50, help="number of strokes (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--rig", type=Path, default=None, help="rig JSON file (default data/rigs/default.json; forehand.json for --style forehand)")
    parser.add_argument("--place-cameras", choices=["auto", "rig"], default="auto",
                        help="auto (default): if the rig's cameras would see the markers in almost no frame (a rig "
                             "built for the other stroke style: the LED face turns away from its cameras), turn the "
                             "camera set to face the player and say so; rig: keep the rig's cameras as given")
    parser.add_argument("--style", choices=["backhand", "forehand"], default=None,
                        help="stroke type (default backhand, or the player's)")
    parser.add_argument("--level", choices=["normal", "vigorous"], default="normal",
                        help="normal: 3-7.5 m/s; vigorous: up to ~15 m/s, IMU saturates now and then")
    parser.add_argument("--frames", action="store_true",
                        help="also render 8-bit IR frames into OUT/frames/ (about 0.1 MB per frame and camera)")
    from mocap.sim import PLAYERS

    parser.add_argument("--player", choices=sorted(PLAYERS), default=None,
                        help="a named simulated player (height, hand, stance, stroke size and speed); "
                             "the settings below change single traits of it")
    parser.add_argument("--height", type=float, default=None, help="player's height, m (1.55-1.95)")
    parser.add_argument("--handed", choices=["right", "left"], default=None, help="playing hand")
    parser.add_argument("--stance-back", type=float, default=None, help="stance behind the end line, m (0.2-0.8)")
    parser.add_argument("--stance-side", type=float, default=None, help="stance sideways (+y), m (-0.4-0.4)")
    parser.add_argument("--stroke-scale", type=float, default=None, help="stroke size factor (0.7-1.5)")
    parser.add_argument("--hit-speed", type=float, default=None, help="paddle speed at the hit, m/s (2-8)")
    parser.add_argument("--occlusion", type=float, default=0.0, metavar="SECONDS",
                        help="one total optical blackout of this length inside every stroke")
    add_force(parser, "OUT")


def run(args) -> int:
    from mocap.base import atomic_dir
    from mocap.base import InputError
    from mocap.sim import simulate

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    if args.strokes < 1:
        raise InputError("must be at least 1", field="--strokes")
    if not args.occlusion >= 0:
        raise InputError("must be a non-negative number of seconds", field="--occlusion")
    who = _player(args)
    check_output_folder(args.out, args.force)
    # built in a staging folder that replaces OUT only once complete (--force: the old OUT goes last)
    with atomic_dir(args.out, overwrite=args.force) as work, progress_bar("simulate", not args.quiet) as bar:
        staged = work / ".recording"
        rec = simulate(staged, rig=args.rig, n_strokes=args.strokes, seed=args.seed, style=args.style or "backhand",
                       level=args.level, occlusion=args.occlusion, frames=args.frames, progress=bar,
                       player=who, place_cameras=args.place_cameras)
        for item in staged.iterdir():
            item.rename(work / item.name)
        staged.rmdir()
    if args.quiet:
        return 0
    duration = float(rec.truth["t"].iloc[-1])
    style = who.style if who is not None else args.style or "backhand"
    by = f" by player {who.name}" if who is not None else ""
    print(f"simulated {args.strokes} {args.level} {style} strokes{by} ({duration:.1f} s, seed {args.seed}) "
          f"→ {args.out}")
    return 0


def _player(args):
    """The Player of the arguments, or None when no player option is given (the default session)."""
    from mocap.base import InputError
    from mocap.sim import player

    traits = {"height": args.height, "handed": args.handed, "stance_back": args.stance_back,
              "stance_side": args.stance_side, "stroke_scale": args.stroke_scale, "hit_speed": args.hit_speed,
              "style": args.style}
    if args.player is None and all(v is None for k, v in traits.items() if k != "style"):
        return None
    try:
        return player(args.player or "default", **traits)
    except ValueError as exc:
        name = str(exc).split()[0]
        raise InputError(str(exc), field="--" + name.replace("_", "-")) from None
