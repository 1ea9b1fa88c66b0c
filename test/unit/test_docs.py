"""The README and the doc/ pages: the README stays short, every relative link and figure points to a
file of the repository (and an anchor to a heading of it), a figure is under doc/ and its page names
the command that makes it, and no page names an issue number."""

import re
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "doc").glob("*.md"))]
README_MAX_LINES = 300

FENCE = re.compile(r"^```.*?^```", re.M | re.S)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"(!?)\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#{1,6} +(.+?) *$", re.M)
ISSUE_NUMBER = re.compile(r"\bissues? *#? *\d+", re.I)


def _prose(text: str) -> str:
    """The page without its code blocks and inline code (where brackets are not links)."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def _anchors(page: Path) -> set[str]:
    """The anchors GitHub gives the page's headings: lower case, punctuation dropped, spaces as
    hyphens, a repeated one numbered."""
    seen, anchors = Counter(), set()
    for heading in HEADING.findall(FENCE.sub("", page.read_text())):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        anchors.add(slug if not seen[slug] else f"{slug}-{seen[slug]}")
        seen[slug] += 1
    return anchors


def _links(page: Path) -> list[tuple[bool, str]]:
    """(is an image, target) of every relative link of the page."""
    return [(bang == "!", target) for bang, target in LINK.findall(_prose(page.read_text()))
            if not re.match(r"[a-z]+:", target)]


def test_the_readme_is_at_most_300_lines():
    assert len(ROOT.joinpath("README.md").read_text().splitlines()) <= README_MAX_LINES


def test_every_page_is_linked_from_the_readme():
    linked = {(ROOT / target.split("#")[0]).resolve() for _, target in _links(ROOT / "README.md")}
    assert [p.name for p in PAGES[1:] if p.resolve() not in linked] == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_and_figure_resolves(page):
    assert _links(page), "a page links at least back to the README"
    broken = []
    for image, target in _links(page):
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.is_file():
            broken.append(f"{target}: no such file")
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            broken.append(f"{target}: no heading #{anchor} in {file.name}")
        elif image and (ROOT / "doc") not in file.parents:
            broken.append(f"{target}: a figure must be under doc/")
    assert broken == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_a_page_names_the_command_that_makes_each_figure_it_shows(page):
    text = page.read_text()
    folders = {(page.parent / target).resolve().relative_to(ROOT / "doc").parts[0]
               for image, target in _links(page) if image}
    assert [f for f in sorted(folders) if f"--out doc/{f}" not in text] == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_page_names_an_issue_number(page):
    assert ISSUE_NUMBER.findall(page.read_text()) == []


def test_the_testing_pages_example_is_the_example_test():
    """doc/testing.md's code is lines of the file the suite runs, in order and unbroken."""
    example = ROOT.joinpath("test", "integration", "test_example_controller.py").read_text().splitlines()
    block = re.search(r"^```python\n(.*?)^```", ROOT.joinpath("doc", "testing.md").read_text(), re.M | re.S)
    lines = block.group(1).splitlines()
    starts = [i for i in range(len(example)) if example[i:i + len(lines)] == lines]
    assert starts, "the block is not a slice of test/integration/test_example_controller.py"
