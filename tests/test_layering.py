"""Data flows one way: mocap → segment → patterns → playback; no stage imports a later one or the app."""
import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ORDER = ["mocap", "segment", "patterns", "playback", "strokelab"]


def _imports(path: Path) -> set:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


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
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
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
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                parts = node.module.split(".")
                if parts[0] == "mocap" and any(x.startswith("_") for x in parts[1:]):
                    offenders.append(f"{rel}: {node.module}")
    assert not offenders, offenders
