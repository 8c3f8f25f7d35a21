"""BENCHMARKS.md: one section run again replaces its own title's section (or is added), dated;
the other sections are left as they were."""

from __future__ import annotations

import pytest

from app.tools import report


def test_a_section_run_again_replaces_its_own_and_leaves_the_rest(tmp_path, monkeypatch):
    def device_stream() -> str:
        return "## Device stream\n\n| a |\n|---|\n| 1 |"

    monkeypatch.setattr(report, "SECTIONS", (device_stream,))
    path = tmp_path / "BENCHMARKS.md"
    path.write_text("# Benchmarks\n\nhead\n\n## Served console\n\nserved\n")
    report.update_report(path, ["device_stream"])  # not there yet: added at the end
    text = path.read_text()
    assert text.startswith("# Benchmarks\n\nhead\n\n## Served console\n\nserved\n\n## Device stream\n\n| a |")
    assert "This section regenerated on " in text and "--section device_stream" in text
    monkeypatch.setattr(report, "SECTIONS", (lambda: "## Device stream\n\n| b |",))
    report.SECTIONS[0].__name__ = "device_stream"
    report.update_report(path, ["device_stream"])
    text = path.read_text()
    assert text.count("## Device stream") == 1 and "| b |" in text and "| a |" not in text
    assert "## Served console\n\nserved\n" in text
    with pytest.raises(ValueError, match="unknown section"):
        report.update_report(path, ["nope"])
