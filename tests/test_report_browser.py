"""The report renders in headless Chromium (skipped where Chromium is not installed)."""
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed (Debian package chromium)")
@pytest.mark.slow
def test_report_renders_in_chromium(tmp_path, sample_path):
    from PIL import Image

    from strokelab.cli import main

    out = tmp_path / "out"
    assert main(["-q", "process", str(sample_path), "--out", str(out), "--stages", "fuse,segment,report"]) == 0
    shot = tmp_path / "shot.png"
    subprocess.run(["bash", str(REPO / "scripts" / "check_report_chromium.sh"), str(out / "report.html"), str(shot)],
                   check=True, timeout=120)
    image = Image.open(shot).convert("L")
    # a blank page is one colour; a page with figures and tables has many
    import numpy as np
    assert len(np.unique(np.asarray(image.resize((120, 900))))) > 50
