"""The ball stream of a recording (``ball.csv``): read and validate.

Two forms, told apart by the header:

* ``t,x,y,z[,flight]`` — ball centres (m) in the table frame at times ``t`` (s); ``x,y,z`` all
  empty where the ball was not seen; ``flight`` an optional integer id (>= 0) of the flight a row
  belongs to (rows of one flight in increasing time);
* ``t,camera,u,v[,flight]`` — undistorted-or-raw ball-centre pixels (px) per camera of the rig
  (``camera`` must name one of the rig's cameras; ``u,v`` both empty where not seen), one row per
  camera and time, triangulated downstream (:func:`playback.ball.recorded_flights`).

:func:`read_ball` returns the frame with ``frame.attrs["form"]`` ``"points"`` or ``"pixels"``.
Bad input raises :class:`mocap.base.InputError` naming file, row and field.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..base import InputError
from ._csv import _read_header, all_or_none_empty, first_true, read_csv, require_finite, require_integers

BALL_FORMS = {"points": ["t", "x", "y", "z"], "pixels": ["t", "camera", "u", "v"]}
"""Required columns of each form of the ball stream."""


def read_ball(path: Path, rig=None, form: str | None = None) -> pd.DataFrame:
    """Read and validate ``ball.csv`` (see the module docstring); ``rig`` names the cameras.
    ``form`` ``"pixels"``: only that form (the ``ball2d`` role, ball2d.csv); None: either."""
    header = _read_header(path)
    found = "points" if "x" in header else "pixels" if "camera" in header else None
    if form is not None and found != form:
        raise InputError(f"missing column (a {path.name} has {','.join(BALL_FORMS[form])})", file=path,
                         field=BALL_FORMS[form][1])
    form = found
    if form is None:
        raise InputError("missing column (a ball stream has x,y,z or camera,u,v)", file=path, field="x")
    columns = BALL_FORMS[form] + (["flight"] if "flight" in header else [])
    frame = read_csv(path, columns, categorical=("camera",) if form == "pixels" else (),
                     separate=("flight",) if "flight" in columns else ())
    value_cols = ("x", "y", "z") if form == "points" else ("u", "v")
    require_finite(frame, path, [c for c in columns if c not in value_cols and c != "camera"])
    all_or_none_empty(frame, path, value_cols)
    if "flight" in columns:
        require_integers(frame, path, "flight", low=0)
        frame["flight"] = frame["flight"].astype(np.int64)
    t = frame["t"].to_numpy()
    group = frame["flight"].to_numpy() if "flight" in columns else np.zeros(len(t), dtype=np.int64)
    same = group[1:] == group[:-1]
    back = (np.diff(t) <= 0) if form == "points" else (np.diff(t) < 0)
    if (i := first_true(same & back)) is not None:
        raise InputError("times must increase within a flight", file=path, row=i + 2, field="t")
    if form == "pixels" and rig is not None:
        if len(rig.cameras) < 2:
            raise InputError(f"the pixels form needs two or more cameras in the rig, got {len(rig.cameras)}",
                             file=path, field="camera")
        names = {cam.name for cam in rig.cameras}
        bad = ~frame["camera"].astype(str).isin(names).to_numpy()
        if (i := first_true(bad)) is not None:
            raise InputError(f"camera {frame['camera'].iloc[i]!r} is not in the rig", file=path, row=i + 2,
                             field="camera")
    frame.attrs["form"] = form
    return frame
