"""The results digest's figures (docs/results/README.md) are generated from the committed
data (training/reports/docs_blocks.py); a block typed or edited by hand, or data changed without
regenerating, fails here."""

from __future__ import annotations

from pathlib import Path

import pytest

from training.reports import docs_blocks as blocks

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def docs_blocks():
    return blocks


def test_the_readmes_generated_blocks_are_what_the_script_writes_from_the_data(docs_blocks):
    assert docs_blocks.README == ROOT / "docs" / "results" / "README.md"
    assert docs_blocks.stale_blocks(docs_blocks.README.read_text()) == [], (
        "docs/results/README.md: a generated block differs from the data: "
        "run .venv/bin/python -m training.reports.docs_blocks")


def test_the_momentum_pages_table_is_what_the_script_writes_from_the_data(docs_blocks):
    text = docs_blocks.MOMENTUM_DOC.read_text()
    assert docs_blocks.stale_blocks(text, docs_blocks.MOMENTUM_BLOCKS) == [], (
        "docs/momentum.md: the transfer table is stale: run .venv/bin/python -m training.reports.docs_blocks")


def test_the_package_page_lists_every_module_with_its_docstring(docs_blocks):
    text = (ROOT / "docs" / "package.md").read_text()
    assert docs_blocks.stale_blocks(text, docs_blocks.PACKAGE_BLOCKS) == [], (
        "docs/package.md: the module list is stale: run .venv/bin/python -m training.reports.docs_blocks")
    for module in sorted((ROOT / "sim").glob("*.py")) + sorted((ROOT / "training").glob("*.py")):
        assert f"`{module.relative_to(ROOT)}`" in text


def test_a_number_edited_by_hand_in_a_block_is_caught(docs_blocks):
    text = docs_blocks.README.read_text()
    block = docs_blocks.block_pattern("transfer").search(text)
    edited = text[:block.start(2)] + block.group(2).replace("94.4", "95.4", 1) + text[block.end(2):]
    assert edited != text
    assert docs_blocks.stale_blocks(edited) == ["transfer"]


def test_every_block_comes_from_a_file_and_a_missing_marker_is_named(docs_blocks):
    with pytest.raises(ValueError, match="no block '<!-- generated: transfer -->'"):
        docs_blocks.render("# a README without blocks\n")


def test_the_verdict_follows_the_interval_of_down_minus_up(docs_blocks):
    assert docs_blocks.verdict({"ci_low": "0.01", "ci_high": "0.3"}) == "down > up"
    assert docs_blocks.verdict({"ci_low": "-0.3", "ci_high": "-0.01"}) == "up > down"
    assert docs_blocks.verdict({"ci_low": "-0.01", "ci_high": "0.3"}) == "unresolved"
