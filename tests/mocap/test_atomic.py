"""The atomic writers leave nothing half-written."""
import pytest

from mocap.base import atomic_dir, write_text


def test_failed_folder_write_leaves_nothing(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as tmp:
            (tmp / "a.csv").write_text("x")
            raise RuntimeError("boom")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_existing_folder_is_refused(tmp_path):
    (tmp_path / "out").mkdir()
    with pytest.raises(FileExistsError):
        with atomic_dir(tmp_path / "out"):
            pass


def test_write_text_replaces(tmp_path):
    p = write_text(tmp_path / "f.txt", "one")
    write_text(p, "two")
    assert p.read_text() == "two"
    assert [x.name for x in tmp_path.iterdir()] == ["f.txt"]


def test_outputs_get_umask_permissions(tmp_path):
    import os
    umask = os.umask(0o022)
    try:
        with atomic_dir(tmp_path / "out") as tmp:
            (tmp / "a").write_text("x")
        p = write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(umask)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o755
    assert p.stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("make", ["mkstemp", "mkdtemp"])
def test_an_unwritable_folder_is_named_by_the_output_not_the_temporary_name(tmp_path, monkeypatch, make):
    import tempfile

    def refuse(prefix, suffix, dir):
        raise PermissionError(13, "Permission denied", f"{dir}/{prefix}abc123{suffix}")

    monkeypatch.setattr(tempfile, make, refuse)
    target = tmp_path / "segments.csv"
    with pytest.raises(PermissionError) as info:
        if make == "mkstemp":
            write_text(target, "x")
        else:
            with atomic_dir(target):
                pass
    assert info.value.filename == str(target) and info.value.strerror == "Permission denied"
