"""Every document the code cites is in the repository, with the section it cites.

The original specification lives outside the repository; its content is restated in
docs/model.md (same section numbers) and the README. A citation of it, of a doc that
does not exist, or of a docs/model.md section that does not exist fails here.
tools/rewrite_citations.py turns the old citations into repository ones.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCANNED_DIRS = ("esail_ros", "msgs_util", "bench", "tests")
THIS_FILE = Path(__file__).resolve()

#: Citations of documents outside the repository (the spec, the shared folder).
OUTSIDE = re.compile(
    r"\bspec\s*§"                      # spec §12
    r"|\bspec/(?:model|service)\.md"   # spec/model.md, spec/service.md
    r"|\bspec\s+Eq\."                  # spec Eq. 15
    r"|\bthe spec's\b"                 # the spec's T_b2g
    r"|\.\./shared|shared/spec"        # paths into the shared folder
)
#: Citations of repository documents: docs/NAME.md with an optional §N, README(.md).
DOC_CITATION = re.compile(r"(?<![\w/.-])(docs/[\w.-]+\.md)(?:\s*§\s*(\d+))?")
README_CITATION = re.compile(r"\bREADME(?:\.md)?\b")
#: Headings of a numbered section: "## 7. Equations of motion …".
SECTION_HEADING = re.compile(r"^#{1,4}\s+(\d+)\.\s", re.MULTILINE)

MODEL_SECTIONS = {
    1: "system and parameters", 2: "frames", 3: "hub", 4: "tethers", 5: "constraints",
    6: "deployment and element division", 7: "equations of motion and the integrator",
    8: "attitude control", 9: "thrust", 10: "jam", 11: "outputs", 12: "initial state",
    13: "termination", 14: "cases", 15: "numerical traps", 16: "invariants",
    17: "feedback thrust law",  # the project's own, after the spec's sixteen
    18: "step-size control",
}


def _scanned_files() -> list[Path]:
    files = []
    for d in SCANNED_DIRS:
        files += [p for p in sorted((REPO / d).rglob("*.py")) if p.resolve() != THIS_FILE]
    return files


def _sections(doc: Path) -> set[int]:
    return {int(n) for n in SECTION_HEADING.findall(doc.read_text(encoding="utf-8"))}


def _where(path: Path, text: str, pos: int) -> str:
    return f"{path.relative_to(REPO)}:{text.count(chr(10), 0, pos) + 1}"


def _rewrite_module():
    spec = importlib.util.spec_from_file_location(
        "rewrite_citations", REPO / "tools" / "rewrite_citations.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_scan_covers_the_code():
    files = _scanned_files()
    assert len(files) > 50
    assert REPO / "esail_ros" / "model" / "kernels.py" in files


def test_no_module_cites_a_document_outside_the_repository():
    found = []
    for path in _scanned_files():
        text = path.read_text(encoding="utf-8")
        found += [f"{_where(path, text, m.start())}: {m.group(0)!r}"
                  for m in OUTSIDE.finditer(text)]
    assert not found, "run tools/rewrite_citations.py:\n" + "\n".join(found)


def test_every_cited_document_and_section_exists():
    missing = []
    for path in _scanned_files():
        text = path.read_text(encoding="utf-8")
        for m in DOC_CITATION.finditer(text):
            doc = REPO / m.group(1)
            if not doc.is_file():
                missing.append(f"{_where(path, text, m.start())}: {m.group(1)} does not exist")
            elif m.group(2) is not None and int(m.group(2)) not in _sections(doc):
                missing.append(f"{_where(path, text, m.start())}: {m.group(1)} has no "
                               f"section {m.group(2)}")
        if README_CITATION.search(text) and not (REPO / "README.md").is_file():
            missing.append(f"{path.relative_to(REPO)}: README.md does not exist")
    assert not missing, "\n".join(missing)


def test_model_doc_keeps_the_spec_numbering_and_topics():
    """§1–§16 in order with the spec's topics, so that "spec §N" maps to "§N", then the
    project's own sections."""
    text = (REPO / "docs" / "model.md").read_text(encoding="utf-8")
    headings = re.findall(r"^## (\d+)\. (.+)$", text, re.MULTILINE)
    assert [int(n) for n, _ in headings] == list(range(1, len(MODEL_SECTIONS) + 1))
    for n, title in headings:
        assert MODEL_SECTIONS[int(n)].split()[0] in title.lower(), (n, title)


def test_model_doc_names_only_tests_that_exist():
    text = (REPO / "docs" / "model.md").read_text(encoding="utf-8")
    cited = re.findall(r"`(tests/[\w/]+\.py)((?:::\w+)?)`", text)
    assert len(cited) > 10
    for path, function in cited:
        source = (REPO / path).read_text(encoding="utf-8")
        if function:
            assert f"def {function[2:]}(" in source, path + function


@pytest.mark.parametrize("old,new", [
    ("initial value (spec §12), and", "initial value (docs/model.md §12), and"),
    ("defaults (spec/model.md §1).", "defaults (docs/model.md §1)."),
    ("(straight tether, spec/model.md section 11)", "(straight tether, docs/model.md §11)"),
    ("Rx(phi) (spec/model.md\n    section 2).", "Rx(phi) (docs/model.md\n    §2)."),
    ("T_b2g(Θ) (spec Eq. 15), the", "T_b2g(Θ) (docs/model.md §2), the"),
    ("# PD attitude law (spec Eq. 35)", "# PD attitude law (docs/model.md §8)"),
    ("T_b2g of spec/model.md Eq. 15 for", "T_b2g of docs/model.md §2 for"),
    ("come from the spec's T_b2g", "come from the T_b2g of docs/model.md §2"),
    ("follows spec/model.md (X, p)", "follows docs/model.md (X, p)"),
    ("see ../shared/spec/model.md §6", "see docs/model.md §6"),
    ("outputs (spec §11) and the invariants of spec §16:",
     "outputs (docs/model.md §11) and the invariants of §16:"),
    ("names of the service (spec/service.md).",
     'names of the service (docs/service.md).'),
    ("the state topics of spec/service.md. Lockstep",
     'the state topics of docs/service.md. Lockstep'),
    ("tether (spec: no damping) this", "tether (docs/model.md §1: no damping) this"),
    ("a spec: str argument and respect of the specification", None),
])
def test_rewrite_of_each_citation_form(old, new):
    rewrite = _rewrite_module().rewrite_text
    out = rewrite(old)
    assert out == (old if new is None else new)
    assert rewrite(out) == out  # idempotent
    assert not OUTSIDE.search(out)


def test_rewrite_leaves_the_readme_service_remark():
    rewrite = _rewrite_module().rewrite_text
    remark = "Changed from spec/service.md, and why; mass (spec §1)"
    assert rewrite(remark, service=False) == "Changed from spec/service.md, and why; mass " \
                                             "(docs/model.md §1)"
