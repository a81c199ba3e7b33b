"""Every committed result has one manifest (docs/results/R/result.toml) that `boxpush regenerate`
reads: what produced it, its networks, and each table it rebuilds; a broken manifest is one line."""

from __future__ import annotations

import pytest

from training.cli import main
from training.studies.manifest import (
    RESULTS_DIR,
    compare_tables,
    every_manifest,
    read_manifest,
    tables_named,
)


def test_every_result_has_a_manifest_whose_tables_are_committed():
    manifests = every_manifest()
    assert {m.result for m in manifests} == {d.name for d in RESULTS_DIR.iterdir() if d.is_dir()}
    tables = [t for m in manifests for t in m.tables]
    assert len({t.name for t in tables}) == len(tables)  # a table's name picks it alone
    for table in tables:
        assert (table.committed / "transfer.csv").is_file(), table.name
        assert "{out}" in table.argv and table.networks, table.name


def test_a_name_picks_a_table_first_then_a_result():
    assert [t.name for t in tables_named("kinematic")] == ["kinematic"]  # the 1000-episode table alone
    assert [t.name for t in tables_named("authors_2019")] == [
        "authors_2019-authors", "authors_2019-ours", "authors_2019-fresh"]
    with pytest.raises(ValueError, match="NAME: expected a table or a result, one of .*got 'nope'"):
        tables_named("nope")
    with pytest.raises(ValueError, match="result 'bench' has no table"):
        tables_named("bench")


def test_the_comparison_names_each_file_that_differs(tmp_path):
    committed, rebuilt = tmp_path / "committed", tmp_path / "rebuilt"
    committed.mkdir()
    rebuilt.mkdir()
    for name in ("transfer.csv", "transfer.md", "transfer_top5.csv", "meta.json"):
        (committed / name).write_text("a\n")
        (rebuilt / name).write_text("a\n")
    (rebuilt / "transfer.md").write_text("b\n")
    (rebuilt / "transfer_top5.csv").unlink()
    got = {path.name: same for path, same in compare_tables(committed, rebuilt)}
    assert got == {"transfer.csv": True, "transfer.md": False, "transfer_top5.csv": False}


@pytest.mark.parametrize("text, message", [
    ("question = 1\nproduced_by = ['x']\n", "question: expected a string"),
    ("question = 'q'\n", "produced_by: expected a list of command lines"),
    ("question = 'q'\nproduced_by = ['x']\nnetworks = 'assets/nowhere'\n",
     "networks: assets/nowhere does not exist"),
    ("question = 'q'\nproduced_by = ['x']\ncolour = 'red'\n", "unknown key"),
    ("question = 'q'\nproduced_by = ['x']\n[[tables]]\nname = 't'\nargv = 'evaluate'\n",
     r"tables\[0\]: argv: expected a list"),
    ("question = [\n", "cannot be parsed"),
])
def test_a_broken_manifest_names_its_file_and_key(tmp_path, text, message):
    (tmp_path / "result.toml").write_text(text)
    with pytest.raises(ValueError, match=message):
        read_manifest(tmp_path)


def test_regenerate_refuses_an_unknown_name_in_one_line(capsys):
    assert main(["regenerate", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NAME: expected a table or a result" in err[0]


def test_a_table_whose_command_fails_is_one_line(tmp_path):
    from training.studies import manifest

    result = tmp_path / "r"
    result.mkdir()
    (result / "result.toml").write_text(
        "question = 'q'\nproduced_by = ['x']\n[[tables]]\nname = 't'\n"
        "argv = ['evaluate', 'nowhere', '--out', '{out}']\n")
    with pytest.raises(ValueError, match="NAME: table 't': `boxpush evaluate` failed; nothing compared"):
        manifest.regenerate("t", tmp_path / "out", echo=lambda line: None, root=tmp_path)
