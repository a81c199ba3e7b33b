"""Every relative link of the docs resolves: each markdown link `[text](path)` and image link
`![alt](path)` in README.md and in every tracked docs/**/*.md points at a path that exists,
relative to the file that holds it (a `#fragment` is stripped first; http(s), mailto and pure
`#anchor` links are not checked). Links inside code blocks and code spans are not links."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", flags=re.S | re.M)
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", flags=re.S)
EXTERNAL = ("http://", "https://", "mailto:")


def docs_files() -> list[Path]:
    """README.md and every docs/**/*.md that git tracks (every one on disk outside a checkout)."""
    try:
        listed = subprocess.run(["git", "ls-files", "README.md", "docs"], cwd=ROOT, check=True,
                                capture_output=True, text=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        listed = ["README.md", *(str(p.relative_to(ROOT)) for p in (ROOT / "docs").rglob("*.md"))]
    return sorted(ROOT / name for name in listed if name.endswith(".md") and (ROOT / name).is_file())


def links(text: str) -> list[str]:
    """The targets of the markdown and image links of `text`, outside code."""
    text = FENCE.sub("", text)
    text = CODE_SPAN.sub("", text)
    return LINK.findall(text)


def broken_links(path: Path) -> list[str]:
    bad = []
    for target in links(path.read_text(encoding="utf-8")):
        if target.startswith(EXTERNAL) or target.startswith("#"):
            continue
        relative = target.split("#", 1)[0]
        if not (path.parent / relative).exists():
            bad.append(target)
    return bad


def test_the_link_finder_sees_links_and_images_and_skips_code():
    text = ("See [a](a.md), ![b](img/b.png \"title\") and [c [d]](c.md#part); "
            "`[not](code.md)`\n```\n[not](block.md)\n```\n[e](https://x.org) [f](#here)\n")
    assert links(text) == ["a.md", "img/b.png", "c.md#part", "https://x.org", "#here"]


def test_a_missing_target_is_reported(tmp_path):
    (tmp_path / "there.md").write_text("x")
    page = tmp_path / "page.md"
    page.write_text("[ok](there.md#a) [gone](missing.md) [web](https://x.org) [anchor](#a)\n")
    assert broken_links(page) == ["missing.md"]


def test_the_docs_are_found():
    names = {str(p.relative_to(ROOT)) for p in docs_files()}
    assert {"README.md", "docs/assumptions.md", "docs/results/README.md"} <= names


@pytest.mark.parametrize("path", docs_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(path):
    assert broken_links(path) == [], f"{path.relative_to(ROOT)}: links to paths that do not exist"
