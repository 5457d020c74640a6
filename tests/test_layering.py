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


# ----------------------------------------------------------------------------- playback's sub-packages
PLAYBACK_ALLOWED = {"robot": set(), "ball": {"robot"}, "rally": {"robot", "ball", "plots"}}
"""Sub-packages of playback each one may import: the robot knows nothing of the ball, the ball uses
the robot's public helpers only, the rally composes both (and draws its figure with playback.plots)."""


def _absolute_imports(path: Path) -> list:
    """(module, names) of every import in ``path``, relative imports made absolute."""
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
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
