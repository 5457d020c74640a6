"""Packaging beyond what pyproject.toml can say: data/ is installed as the package ``strokelab_data``.

The data files (rigs, robot URDF, sample recording) stay in the repository's top-level data/ folder
and ship inside the wheel; mocap.rig.DATA_DIR finds them in either place.
"""
from setuptools import find_packages, setup

STAGES = ["mocap", "segment", "patterns", "playback", "strokelab"]

setup(
    packages=find_packages(include=[p for s in STAGES for p in (s, f"{s}.*")]) + ["strokelab_data"],
    package_dir={"strokelab_data": "data"},
)
