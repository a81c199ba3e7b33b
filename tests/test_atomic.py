import pytest

from sim.atomic import atomic_path, write_text


def test_failed_write_leaves_the_old_file(tmp_path):
    target = tmp_path / "result.csv"
    write_text(target, "finished result\n")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "finished result\n"
    assert [p.name for p in tmp_path.iterdir()] == ["result.csv"]  # no temp file left


def test_temp_path_keeps_the_suffix_and_lands(tmp_path):
    with atomic_path(tmp_path / "sub" / "fig.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path / "sub"
        tmp.write_bytes(b"png")
    assert (tmp_path / "sub" / "fig.png").read_bytes() == b"png"
    assert oct((tmp_path / "sub" / "fig.png").stat().st_mode & 0o777) == "0o644"
