"""Fixtures of the playback tests: one simulated humanoid arm per test module."""
import pytest

from playback.robot import Arm


@pytest.fixture(scope="module")
def arm():
    """The default arm (data/robots URDF in a headless pybullet client), closed after the module."""
    a = Arm()
    yield a
    a.close()
