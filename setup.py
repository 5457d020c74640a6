"""Packaging beyond what pyproject.toml can say: data/ is installed as the package ``strokelab_data``.

The data files (rigs, robot URDF, sample recording) stay in the repository's top-level data/ folder
and ship inside the wheel; mocap.rig.DATA_DIR finds them in either place. Folders that hold only
data (data/<kind>/, <package>/schemas/) are listed as packages of their own, with their files as
package data, so setuptools installs them without warnings.
"""
from pathlib import Path

from setuptools import find_packages, setup

STAGES = ["mocap", "segment", "patterns", "playback", "strokelab"]
HERE = Path(__file__).resolve().parent

code = find_packages(include=[p for s in STAGES for p in (s, f"{s}.*")])
schemas = [f"{p}.schemas" for p in code if (HERE.joinpath(*p.split(".")) / "schemas").is_dir()]
kinds = sorted(d.name for d in (HERE / "data").iterdir() if d.is_dir() and d.name.isidentifier()
               and d.name != "__pycache__")
data = ["strokelab_data"] + [f"strokelab_data.{k}" for k in kinds]

setup(
    packages=code + schemas + data,
    package_dir={"strokelab_data": "data"},
    package_data={**{p: ["*.json"] for p in schemas}, **{p: ["*"] for p in data[1:]}},
)
