"""mocap.io: recordings in and out.

Owns the v1 recording (:class:`Recording`, reader and its JSON schema), the rig file
(:class:`Rig`, :class:`Paddle`, :class:`ImuSpec`, the cameras' entries), C3D import and the JSON
reading helpers. Bad input raises :class:`mocap.base.InputError` (re-exported here with the atomic
writers, which live in :mod:`mocap.base` because the Trajectory writes through them too).
Imports only :mod:`mocap.base`.
"""
from ..base import InputError, atomic_dir, atomic_path, write_bytes, write_csv, write_text
from ._jsonio import read_json_object, short_message
from ._rig import (DATA_DIR, DEFAULT_RIG, DISTANCE_NOISE, Camera, ImuSpec, Paddle, Rig, layout_ambiguity,
                   layout_warning, load_rig, look_at)
from ._recording import (DEFAULT_FILES, OPTICAL_ROLES, STREAM_COLUMNS, Recording, format_summary, load_recording, roles_except,
                         summarize)
from ._reader import SCHEMA_PATH, read_frame, read_recording, session_schema
from ._c3d import C3DPoints, body_frame, import_c3d, read_c3d, rest_window
from ._ball import BALL_FORMS, read_ball
from ._csv import stream_arrays
from ._hints import folder_warnings

__all__ = ["InputError", "atomic_dir", "atomic_path", "write_bytes", "write_csv", "write_text",
           "read_json_object", "short_message", "DATA_DIR", "DEFAULT_RIG", "DISTANCE_NOISE", "Camera", "ImuSpec",
           "Paddle", "Rig", "layout_ambiguity", "layout_warning", "load_rig", "look_at", "DEFAULT_FILES",
           "OPTICAL_ROLES", "STREAM_COLUMNS", "Recording", "format_summary",
           "load_recording", "roles_except", "summarize", "SCHEMA_PATH", "read_frame", "read_recording", "session_schema",
           "C3DPoints", "body_frame", "import_c3d", "read_c3d", "rest_window", "BALL_FORMS", "read_ball",
           "stream_arrays", "folder_warnings"]
