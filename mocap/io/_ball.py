"""The ball streams of a recording: read and validate (recording v1).

Two roles, one form each:

* ``ball`` (ball.csv), the **points** form ``t,x,y,z[,flight]``: ball centres (m) in the table
  frame at times ``t`` (s), strictly increasing over the file; a frame without a ball has no row
  (no empty cells); ``flight`` an optional integer id of the flight a row belongs to (a flight
  runs from one hit to the next, so its rows are consecutive);
* ``ball2d`` (ball2d.csv), the **pixels** form ``t,camera,u,v``: ball detections per camera frame
  in raw pixels, checked like markers.csv (:func:`mocap.io._pixels.check_pixel_stream`; ``u,v``
  both empty: no ball seen in that frame), triangulated downstream
  (:func:`playback.ball.recorded_flights`). An optional ``flight`` column is read as in ball.csv
  (a strokelab extension: the spec names it for ball.csv only).

:func:`read_ball` returns the frame with ``frame.attrs["form"]`` ``"points"`` or ``"pixels"``.
Bad input raises :class:`mocap.base.InputError` naming file, row and field.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..base import InputError
from ._csv import _read_header, read_csv, require_finite, require_increasing, require_integers
from ._pixels import check_pixel_stream
from ._plausible import check_positions

BALL_FORMS = {"points": ["t", "x", "y", "z"], "pixels": ["t", "camera", "u", "v"]}
"""Required columns of each form of the ball stream."""
ROLE_FORMS = {"ball": "points", "ball2d": "pixels"}
"""The form of each ball role of session.json ``files``."""


def read_ball(path: Path, rig=None, form: str | None = None, session: dict | None = None) -> pd.DataFrame:
    """Read and validate a ball stream (see the module docstring).

    Parameters
    ----------
    path : Path
        The CSV file.
    rig : Rig, optional
        The recording's rig: its cameras (names, image sizes, rates) check the pixels form; without
        one only the columns, times and flights are checked.
    form : {"points", "pixels"}, optional
        The form the file must have (the recording reader gives the role's, :data:`ROLE_FORMS`);
        None: told apart by the header (a ball file outside a recording).
    session : dict, optional
        session.json (whether a camera's ``rate_hz`` is declared); with ``rig``.

    Returns
    -------
    DataFrame
        The form's columns (float64; ``camera`` categorical; ``flight`` int64 when present),
        ``attrs["form"]`` the form.
    """
    header = _read_header(path)
    found = "points" if "x" in header else "pixels" if "camera" in header else None
    if form is not None and found != form:
        other = "ball.csv (files.ball)" if form == "pixels" else "ball2d.csv (files.ball2d)"
        raise InputError(f"missing column (a {form} ball stream is {','.join(BALL_FORMS[form])}"
                         f"{'[,flight]' if form == 'points' else ''}; the other form belongs in {other})",
                         file=path, field=BALL_FORMS[form][1])
    form = found
    if form is None:
        raise InputError("missing column (a ball stream has x,y,z or camera,u,v)", file=path, field="x")
    columns = BALL_FORMS[form] + (["flight"] if "flight" in header else [])
    frame = read_csv(path, columns, categorical=("camera",) if form == "pixels" else (),
                     separate=("flight",) if "flight" in columns else ())
    if form == "points":        # a frame without a ball has no row: every cell is a number
        require_finite(frame, path, [c for c in columns if c != "camera"])
        require_increasing(frame["t"].to_numpy(), path)
        check_positions(frame, path, ("x", "y", "z"))
    else:
        require_finite(frame, path, [c for c in columns if c not in ("camera", "u", "v")])
        if rig is not None:
            if len(rig.cameras) < 2:
                raise InputError(f"the pixels form needs two or more cameras in the rig, got {len(rig.cameras)}",
                                 file=path, field="camera")
            check_pixel_stream(frame, path, rig, session or rig.to_session(), what="ball")
        else:
            require_increasing(frame["t"].to_numpy(), path, strict=False)
    if "flight" in columns:
        _check_flights(frame, path)
    frame.attrs["form"] = form
    return frame


def _check_flights(frame, path: Path) -> None:
    """``flight``: integer ids, each flight's rows consecutive (a flight is one stretch of time)."""
    require_integers(frame, path, "flight")
    frame["flight"] = frame["flight"].astype(np.int64)
    ids = frame["flight"].to_numpy()
    starts = np.flatnonzero(np.concatenate([[True], ids[1:] != ids[:-1]]))
    seen = ids[starts]
    order = np.argsort(seen, kind="stable")
    again = np.flatnonzero(np.diff(seen[order]) == 0)
    if len(again):
        k = int(min(order[again + 1]))           # the first stretch that repeats an earlier flight
        raise InputError(f"flight {int(seen[k])} starts again after flight {int(seen[k - 1])} "
                         "(a flight runs from one hit to the next: its rows must be consecutive)",
                         file=path, row=int(starts[k]) + 1, field="flight")
