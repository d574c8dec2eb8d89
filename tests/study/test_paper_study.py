"""The committed paper study (docs/paper_study): its stages.json matches the committed files, and its
report links only files of its own folder and prints no absolute path."""

from __future__ import annotations

import json
import re
from pathlib import Path

from codesign.study.report import local_links
from codesign.study.runner import STAGE_NAMES, _stable
from codesign.study.state import digest_of, sha256_file

PAPER = Path(__file__).resolve().parents[2] / "docs" / "paper_study"


def test_stages_json_digests_match_the_committed_files():
    record = json.loads((PAPER / "stages.json").read_text())
    stages = record["stages"]
    assert list(stages) == list(STAGE_NAMES)
    committed = [s for s in STAGE_NAMES if (PAPER / s).is_dir()]
    assert committed == ["policy", "select", "evaluate", "report"]  # export/ and bundle/ are rebuilt, not kept
    checked = 0
    for stage in committed:
        entry = stages[stage]
        on_disk = sorted(p.relative_to(PAPER / stage).as_posix() for p in (PAPER / stage).rglob("*") if p.is_file())
        assert on_disk == sorted(entry["files"]), stage
        for rel, sha in entry["files"].items():
            assert sha256_file(PAPER / stage / rel) == sha, f"{stage}/{rel}"
            checked += 1
        assert entry["digest"] == digest_of(entry["files"], _stable), stage
    assert checked >= 30


def test_the_committed_report_links_only_its_own_files():
    report = PAPER / "report"
    page = (report / "index.html").read_text()
    links = local_links(page)
    assert len(links) >= 14
    for link in links:
        assert "://" not in link and not link.startswith("/") and ".." not in link, link
        assert (report / link).is_file(), link
    assert not re.search(r"(?<![\w.])/(tmp|work|home|root|runs)/", page)
    assert "select 5 s" not in page and "select task1 59 min" in page
    rows = json.loads((report / "provenance.json").read_text())
    assert rows and all(r["matches_stages_json"] is not False for r in rows)
