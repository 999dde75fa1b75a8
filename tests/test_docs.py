"""docs/: every document the code, the presets, the studies and the README cite exists in
the repository, with the section cited; nothing cites the brief (DESIGN.md), which a
reader of the repository cannot open."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("models", "smo", "tuning", "studies", "tests", "benchmarks")
#: a ``docs/`` file name and an optional ``, "Section"`` right after it
CITE = re.compile(r'docs/([a-z_-]+\.md)(?:,\s*"([^"]+)")?')


def _texts():
    for pkg in SOURCES:
        for path in sorted((ROOT / pkg).rglob("*")):
            if path.suffix in (".py", ".toml", ".md") and path.is_file():
                yield path, path.read_text(encoding="utf-8")
    yield ROOT / "README.md", (ROOT / "README.md").read_text(encoding="utf-8")
    for path in sorted((ROOT / "docs").glob("*.md")):
        yield path, path.read_text(encoding="utf-8")


def _headings(path):
    lines = path.read_text(encoding="utf-8").splitlines()
    return [ln.lstrip("#").strip() for ln in lines if ln.startswith("#")]


def test_every_cited_document_and_section_exists():
    cited = 0
    for path, text in _texts():
        assert "DESIGN.md" not in text or path.name == "test_docs.py", path
        for name, section in CITE.findall(text):
            doc = ROOT / "docs" / name
            assert doc.is_file(), f"{path.relative_to(ROOT)} cites docs/{name}"
            if section:
                section = " ".join(section.split())  # a citation may wrap a line
                heads = _headings(doc)
                assert any(h.startswith(section) for h in heads), (path.name, name, section)
            cited += 1
    assert cited >= 37  # the citations that pointed at the brief, and more


def test_the_docs_link_each_other_and_exist():
    for path in sorted((ROOT / "docs").glob("*.md")):
        for link in re.findall(r"\]\(([a-z_-]+\.md)\)", path.read_text(encoding="utf-8")):
            assert (ROOT / "docs" / link).is_file(), (path.name, link)
    for name in ("architecture.md", "physics.md", "metrics.md", "sensors.md"):
        assert (ROOT / "docs" / name).is_file(), name
