"""Fixtures of the playback tests: one simulated humanoid arm per test module."""
import pytest

from playback.robot import Arm


@pytest.fixture(scope="module")
def arm():
    """The default arm (data/robots URDF in a headless pybullet client), closed after the module."""
    a = Arm()
    yield a
    a.close()


@pytest.fixture(scope="module")
def near_body_stroke(arm):
    """``make(amplitude, wrist=0.2)``: a 1.5 s, 200 Hz paddle trajectory of the arm swinging its joints
    by ``amplitude`` (rad; the last joint by ``wrist`` × ``amplitude``) about a forearm-across-the-chest
    posture (0.35: passes 3 mm from the body; 0.6: into it, past the velocity limits; 0.6 with
    ``wrist=2.5``: also past the last joint's position limits)."""
    import numpy as np
    from mocap.base import Trajectory

    def make(amplitude: float, wrist: float = 0.2) -> Trajectory:
        t = np.arange(300) * 0.005
        q_path = np.array([0.3, 0.05, 1.2, 1.3, 0.0, 0.8, 0.0]) + amplitude * np.sin(2 * np.pi * t)[:, None] \
            * np.array([1, 0.5, -0.5, 0.6, 0.5, -0.5, wrist])
        poses = [arm.fk(q) for q in q_path]
        return Trajectory(t, np.array([a for a, _ in poses]), np.array([b for _, b in poses]),
                          np.zeros((len(t), 3)), np.zeros((len(t), 3)))
    return make
