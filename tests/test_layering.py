"""Data flows one way: mocap → segment → patterns → playback; no stage imports a later one or the app."""
import ast
from functools import lru_cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ORDER = ["mocap", "segment", "patterns", "playback", "strokelab"]


@lru_cache(maxsize=None)
def _import_nodes(path: Path) -> tuple:
    """The ``import`` and ``from … import`` statements of ``path`` (anywhere in it), parsed and walked
    once for all the tests of this module (they read the same files; sources do not change in a run)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return tuple(node for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom)))


@lru_cache(maxsize=None)
def _imports(path: Path) -> frozenset:
    names = set()
    for node in _import_nodes(path):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return frozenset(names)


@pytest.mark.parametrize("stage", ORDER[:-1])
def test_stage_imports_only_earlier_stages(stage):
    later = set(ORDER[ORDER.index(stage) + 1:])
    offenders = {str(p.relative_to(REPO)): sorted(_imports(p) & later)
                 for p in (REPO / stage).rglob("*.py") if _imports(p) & later}
    assert not offenders, f"{stage} imports later stages: {offenders}"


# ------------------------------------------------------------------ inside mocap
MOCAP_ALLOWED = {
    "base": set(),                                      # the shared base imports no other sub-package
    "io": {"base"},
    "inertial": {"base", "io"},
    "optical": {"base", "io"},
    "fusion": {"base", "io", "inertial", "optical"},
    "sim": {"base", "io", "inertial", "optical", "fusion"},
}
"""Which mocap sub-packages each sub-package may import (the order data flows in)."""


def _mocap_imports(path: Path, package: str) -> set:
    """mocap sub-packages imported by ``path`` (a module of ``mocap.<package>``), absolute or relative."""
    names = set()
    for node in _import_nodes(path):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "mocap" and len(parts) > 1:
                    names.add(parts[1])
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.split(".")[0] == "mocap":
                parts = node.module.split(".")
                names.update([parts[1]] if len(parts) > 1 else [a.name for a in node.names])
            elif node.level == 2:        # from ..x import y: a sibling sub-package
                names.update([node.module.split(".")[0]] if node.module else [a.name for a in node.names])
            elif node.level > 2:
                names.add("<beyond mocap>")
    return names - {package}


@pytest.mark.parametrize("package", sorted(MOCAP_ALLOWED))
def test_mocap_subpackage_imports_only_earlier_ones(package):
    offenders = {}
    for p in (REPO / "mocap" / package).rglob("*.py"):
        bad = _mocap_imports(p, package) - MOCAP_ALLOWED[package]
        if bad:
            offenders[str(p.relative_to(REPO))] = sorted(bad)
    assert not offenders, f"mocap.{package} imports: {offenders}"


@pytest.mark.parametrize("package", sorted(MOCAP_ALLOWED))
def test_mocap_subpackage_imports_nothing_outside_mocap(package):
    stages = set(ORDER) - {"mocap"}
    offenders = {str(p.relative_to(REPO)): sorted(_imports(p) & stages)
                 for p in (REPO / "mocap" / package).rglob("*.py") if _imports(p) & stages}
    assert not offenders, f"mocap.{package} imports other stages: {offenders}"


def test_no_private_module_of_mocap_is_imported_from_outside_its_subpackage():
    """Private modules (``_name.py``) are implementation: other packages use the sub-package's names."""
    offenders = []
    for p in REPO.rglob("*.py"):
        rel = p.relative_to(REPO)
        if rel.parts[0] in (".git", "build") or "site-packages" in rel.parts:
            continue
        for node in _import_nodes(p):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                parts = node.module.split(".")
                if parts[0] == "mocap" and any(x.startswith("_") for x in parts[1:]):
                    offenders.append(f"{rel}: {node.module}")
    assert not offenders, offenders


# ----------------------------------------------------------------------------- playback's sub-packages
PLAYBACK_ALLOWED = {"robot": set(), "ball": set(), "rally": {"robot", "ball", "plots"}}
"""Sub-packages of playback each one may import: the robot knows nothing of the ball, the ball
nothing of the robot, the rally composes both (and draws its figure with playback.plots)."""


def _absolute_imports(path: Path) -> list:
    """(module, names) of every import in ``path``, relative imports made absolute."""
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    out = []
    for node in _import_nodes(path):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            out.append((module, [alias.name for alias in node.names]))
    return out


def _playback_sub(module: str):
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "playback" else None


@pytest.mark.parametrize("sub", sorted(PLAYBACK_ALLOWED))
def test_playback_subpackages_import_only_what_they_compose(sub):
    offenders = {}
    for path in (REPO / "playback" / sub).rglob("*.py"):
        for module, _ in _absolute_imports(path):
            other = _playback_sub(module)
            if module == "playback" or (other is not None and other != sub and other not in PLAYBACK_ALLOWED[sub]):
                offenders.setdefault(str(path.relative_to(REPO)), []).append(module)
    assert not offenders, f"playback.{sub} imports what it may not: {offenders}"


def test_no_private_name_crosses_a_module_boundary():
    """Across playback's modules only public names are imported; across its sub-packages only
    through the sub-package itself (``playback.robot``, not ``playback.robot._arm``)."""
    offenders = []
    for path in (REPO / "playback").rglob("*.py"):
        here = _playback_sub(".".join(path.relative_to(REPO).with_suffix("").parts))
        for module, names in _absolute_imports(path):
            if not module.startswith("playback"):
                continue
            private = [n for n in names if n.startswith("_") and n != "__future__"]
            crosses = (_playback_sub(module) not in (None, here)
                       and any(p.startswith("_") for p in module.split(".")[2:]))
            if private or crosses:
                offenders.append((str(path.relative_to(REPO)), module, private))
    for path in (REPO / "tests" / "playback").rglob("*.py"):
        for module, names in _absolute_imports(path):
            if module.startswith("playback") and (any(p.startswith("_") for p in module.split("."))
                                                  or any(n.startswith("_") for n in names)):
                offenders.append((str(path.relative_to(REPO)), module, names))
    assert not offenders, offenders
