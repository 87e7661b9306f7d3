"""Every "SPEC x.y" reference in the repository names a section of docs/spec.md."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "docs" / "spec.md"
SCANNED = ("jaxlcs", "envs", "experiments", "tests", "notebooks", "docs")
SUFFIXES = (".py", ".md", ".ipynb")

# "SPEC 2.7", "SPEC §4", "SPEC 1.12-1.16, §3", "SPEC 1.1 / 5.2", "SPEC 4.3, 4.4, 4.9": the first
# number may be a whole section; later ones must be dotted or carry a §, so that prose such as
# "SPEC 5.2, 29 moves" does not read as a reference to section 29.
_FIRST = r"§?\d+(?:\.\d+)*"
_MORE = r"(?:§\d+(?:\.\d+)*|\d+\.\d+(?:\.\d+)*)"
REFERENCE = re.compile(rf"SPEC ({_FIRST}(?:\s*(?:[-–,/]|and)\s*{_MORE})*)")
NUMBER = re.compile(r"\d+(?:\.\d+)*")
HEADING = re.compile(r"^#{2,4}\s+§?(\d+(?:\.\d+)*)\.?\s", re.MULTILINE)


def spec_sections() -> set[str]:
    return set(HEADING.findall(SPEC.read_text(encoding="utf-8")))


def references() -> dict[str, list[str]]:
    """{section number: [files citing it]} over the scanned files (spec.md itself excluded)."""
    found: dict[str, list[str]] = {}
    paths = [ROOT / "README.md"]
    for folder in SCANNED:
        paths += [p for p in sorted((ROOT / folder).rglob("*")) if p.suffix in SUFFIXES]
    for path in paths:
        if path == SPEC or not path.is_file():
            continue
        for match in REFERENCE.finditer(path.read_text(encoding="utf-8", errors="replace")):
            for number in NUMBER.findall(match.group(1)):
                found.setdefault(number, []).append(str(path.relative_to(ROOT)))
    return found


def test_spec_has_numbered_sections():
    sections = spec_sections()
    assert {"0", "1", "2", "3", "4", "5", "6", "8", "9"} <= sections
    assert {"1.1", "2.7", "4.8", "5.2", "8.1"} <= sections


def test_every_spec_reference_has_a_section():
    refs = references()
    assert len(refs) > 50, "the scan found too few references: has the layout changed?"
    missing = {n: sorted(set(files)) for n, files in refs.items() if n not in spec_sections()}
    assert not missing, f"SPEC references without a heading in docs/spec.md: {missing}"


def test_the_reference_pattern():
    def numbers(text):
        return [n for m in REFERENCE.finditer(text) for n in NUMBER.findall(m.group(1))]

    assert numbers("(SPEC 1.12-1.16, §3)") == ["1.12", "1.16", "3"]
    assert numbers("SPEC §0-§3 and SPEC 6;") == ["0", "3", "6"]
    assert numbers("(SPEC 1.1 / 5.2)") == ["1.1", "5.2"]
    assert numbers("SPEC 5.2, 29 moves") == ["5.2"]
    assert numbers("SPEC's first defaults, SPEC.md") == []
