"""``strokelab calibrate --images DIR --pattern chessboard:COLSxROWS:SQUARE_M --out rig.json``."""
from __future__ import annotations

from ._args import add_force, parse_vector

NAME = "calibrate"
HELP = "calibrate the IR cameras from chessboard images and write a rig JSON"
DESCRIPTION = """Calibrate the IR cameras from chessboard images and write a rig JSON.

Image folder layout:
  DIR/<camera>/<view>.png   chessboard views, one sub-folder per camera (folder name = camera name).
                            The same file name in two camera folders = taken at the same instant
                            (these give the extrinsics between the cameras, cv2.stereoCalibrate);
                            views in one folder only serve that camera's intrinsics (cv2.calibrateCamera).
  DIR/<camera>/table.png    the board lying face up on the table, its COLS direction along the table's
                            x axis (towards the opponent), its first inner corner at --board-origin:
                            it defines the world (table) frame (cv2.solvePnP). The cameras must be on the
                            player's side of the board (this resolves the board's 180-degree ambiguity).
Pattern: COLS x ROWS inner corners (COLS != ROWS), squares of SQUARE_M metres.
Each camera needs at least 3 usable views and a usable table.png; each further camera at least 3
views shared with the first camera. Paddle, IMU and camera rates come from --base-rig."""
ORDER = 35


def add_arguments(parser) -> None:
    parser.add_argument("--images", required=True, metavar="DIR", help="calibration image folder (layout above)")
    parser.add_argument("--pattern", required=True, metavar="chessboard:COLSxROWS:SQUARE_M",
                        help="board: inner corners and square side, e.g. chessboard:9x6:0.05")
    parser.add_argument("--out", required=True, metavar="RIG.json", help="rig file to write")
    parser.add_argument("--board-origin", default="0,0,0", metavar="X,Y,Z",
                        help="table-frame position (m) of the table board's first inner corner (default 0,0,0), "
                             "e.g. --board-origin -0.6,0.3,0")
    parser.add_argument("--base-rig", default=None, metavar="FILE",
                        help="rig file giving paddle, IMU and camera rates (default: the default rig)")
    parser.add_argument("--free-k3", action="store_true", help="also estimate the k3 distortion term")
    add_force(parser, "RIG.json")


def run(args) -> int:
    from mocap.optical import calibrate_rig, save_rig
    from mocap.optical import Chessboard
    from mocap.io import DEFAULT_RIG, load_rig

    from ..outputs import check_output_file
    from ..progress import progress_bar

    board = Chessboard.parse(args.pattern)
    origin = parse_vector(args.board_origin, 3, "--board-origin")
    check_output_file(args.out, args.force)
    base = load_rig(args.base_rig or DEFAULT_RIG)
    with progress_bar("calibrate", not args.quiet) as bar:
        rig, report = calibrate_rig(args.images, board, base, origin, fix_k3=not args.free_k3, progress=bar)
    save_rig(rig, report, args.out)
    if args.quiet:
        return 0
    for name, r in report["cameras"].items():
        print(f"{name}: {r['views']} views, fx {r['fx']:.2f} fy {r['fy']:.2f} px, RMS {r['rms_px']:.3f} px, "
              f"table RMS {r['table_rms_px']:.3f} px")
    for pair, r in report["pairs"].items():
        print(f"{pair}: {r['views']} shared views, stereo RMS {r['rms_px']:.3f} px, baseline {r['baseline_m']:.3f} m")
    print(f"wrote {args.out}")
    return 0
