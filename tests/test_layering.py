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
