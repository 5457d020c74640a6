"""strokelab predict REC [--hit-x X] --out OUT: hitting-point predictions on a recording's ball flights."""
from pathlib import Path

from mocap.base import InputError

from ._args import add_force, check_not_recording

NAME = "predict"
HELP = "predict where each recorded ball flight (ball.csv) crosses the hitting plane: predictions.csv + figure"
ORDER = 58
OUTPUTS = ("predictions.csv", "predictions.png")


def add_arguments(p):
    p.add_argument("recording", type=Path, metavar="REC", help="recording folder (session.json) with a ball stream")
    p.add_argument("--hit-x", type=float, default=None, help="hitting plane x (m, table frame; default -0.30)")
    p.add_argument("--hit-before", type=float, default=None, metavar="S",
                   help="instead of --hit-x, each flight's own plane: where its ball is S s before its last "
                        "observation (the receiver's hit; issue 15's real flights: 0.04)")
    p.add_argument("--out", type=Path, required=True, help="output folder (created; files written atomically)")
    p.add_argument("--every", type=float, default=0.02, help="time between predictions (s, default 0.02)")
    add_force(p, "OUT/predictions.csv and OUT/predictions.png")


def run(args) -> int:
    from mocap.base import atomic_path
    from mocap.io import read_recording, roles_except, write_csv
    from playback.ball import HIT_X, predict_recorded
    from playback.plots import plot_predictions

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    if args.every <= 0:
        raise InputError("must be > 0", field="every")
    if args.hit_before is not None and (args.hit_before < 0 or args.hit_x is not None):
        raise InputError("must be >= 0 and not given with --hit-x", field="hit-before")
    check_not_recording(args.out, args.recording)
    check_output_folder(args.out, args.force, OUTPUTS)
    rec = read_recording(args.recording, skip=roles_except("ball", "ball2d"))     # the ball streams alone
    ball = rec.streams.get("ball", rec.streams.get("ball2d"))
    if ball is None:
        raise InputError("has no ball stream (files.ball or files.ball2d in session.json)",
                         file=args.recording / "session.json", field="files.ball")
    with progress_bar("predict", not args.quiet):
        table = predict_recorded(ball, rec.rig.cameras, HIT_X if args.hit_x is None else args.hit_x,
                                 args.every, args.hit_before)
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "predictions.csv", table)
    with atomic_path(args.out / "predictions.png") as tmp:
        plot_predictions(table).savefig(tmp, format="png", dpi=110)
    if not args.quiet:
        scored = table.dropna(subset=["err_mm"])
        print(f"{table['flight'].nunique()} flights, {len(table)} predictions "
              f"({len(scored)} with an observed crossing, median error "
              f"{scored['err_mm'].median() if len(scored) else float('nan'):.1f} mm; "
              f"{_lead_medians(scored)}) → {args.out}/predictions.csv")
    return 0


def _lead_medians(scored) -> str:
    """Median error (mm) of the predictions made 190-210 ms and 40-60 ms before the observed crossing."""
    parts = []
    for lead in (200, 50):
        near = scored[(scored["lead_ms"] - lead).abs() < 10]["err_mm"]
        parts.append(f"{near.median() if len(near) else float('nan'):.1f} mm at {lead} ms")
    return ", ".join(parts)
