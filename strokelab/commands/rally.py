"""``strokelab rally``: a simulated rally against the pitching machine (ball flight, prediction, stroke, contact)."""
from __future__ import annotations

from pathlib import Path

from ._args import add_force, check_not_recording, parse_vector, warn_long_patterns

NAME = "rally"
HELP = "simulate a rally: serves, hit prediction, retargeted strokes on the arm, contact; rally.csv + summary + figure"
DESCRIPTION = (
    "strokelab rally OUT --balls 100 --seed S [--target X,Y] [--patterns FILE] [--serves nominal|rally] serves "
    "balls from the pitching machine, predicts each hitting point from simulated stereo observations, retargets a "
    "stroke pattern (FILE, OUT/patterns.json if present, else patterns learned from data/sample) to it, "
    "replays it on the simulated arm and resolves the contact in pybullet. Writes OUT/rally.csv "
    "(ball,hit,returned,land_x,land_y,target_x,target_y,pred_err_m,pred_err_s,reason: why a ball was not hit or not returned), OUT/rally.json (summary) "
    "and OUT/rally.png.")
ORDER = 90
OUTPUTS = ("rally.csv", "rally.json", "rally.png")


def add_arguments(parser) -> None:
    parser.add_argument("out", metavar="OUT", help="output folder")
    parser.add_argument("--balls", type=int, default=100, help="number of served balls (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--target", type=str, default=None, metavar="X,Y",
                        help="aimed landing point on the opponent's court (m, table frame; default 1.95,0), "
                             "e.g. --target 2.2,-0.4")
    parser.add_argument("--patterns", type=str, default=None, metavar="FILE",
                        help="patterns.json (default OUT/patterns.json if present, else learned from data/sample)")
    parser.add_argument("--serves", choices=("nominal", "rally"), default="nominal",
                        help="serve distribution: nominal (slow topspin machine balls, the default) or rally "
                             "(an amateur opponent's hits: 3.5-11 m/s over the net, topspin and backspin, anywhere on the half)")
    add_force(parser, "OUT/rally.csv, rally.json and rally.png")


def run(args) -> int:
    from mocap.base import InputError
    from patterns.patternset import PatternSet
    from playback.ball import NET_X, TABLE_LENGTH, TABLE_WIDTH
    from playback.rally import RallyConfig, rally
    from strokelab.defaults import default_patterns

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    if args.balls < 1:
        raise InputError("must be at least 1", field="--balls")
    target = parse_vector(args.target, 2, "--target") if args.target else None
    if target is not None and not (NET_X < target[0] <= TABLE_LENGTH and abs(target[1]) <= TABLE_WIDTH / 2):
        raise InputError("target is not on the opponent's court (1.37 < x <= 2.74, |y| <= 0.7625)", field="--target")
    check_not_recording(args.out)
    out = check_output_folder(Path(args.out), args.force, OUTPUTS)
    path = Path(args.patterns) if args.patterns else out / "patterns.json"
    patterns = PatternSet.load(path) if (args.patterns or path.is_file()) else default_patterns()
    warn_long_patterns(patterns)
    with progress_bar("rally", not args.quiet) as bar:
        result = rally(args.balls, args.seed, target, patterns, config=RallyConfig(serves=args.serves), progress=bar)
    result.save(out)
    if args.quiet:
        return 0
    s = result.summary()
    print(f"{s['balls']} balls: hit {100 * s['hit_rate']:.0f} %, returned {100 * s['returned_rate']:.0f} %, "
          f"within 30 cm {100 * s['within_30cm_rate']:.0f} %, prediction error median "
          f"{1000 * s['pred_err_m_median']:.1f} mm / {1000 * s['pred_err_s_abs_median']:.1f} ms; "
          f"{s['real_time_factor']:.2f}x real time → {out / 'rally.csv'}")
    return 0
