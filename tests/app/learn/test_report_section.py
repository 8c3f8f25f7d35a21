"""The report's Learning environments section (what make bench writes into BENCHMARKS.md)."""

from __future__ import annotations

import re

import pytest

pytest.importorskip("gymnasium", reason="the [learn] extra (make test installs it)")

from app.tools import report, report_local  # noqa: E402


def test_the_section_reports_both_columns_for_every_enabled_constraint_and_the_speeds(monkeypatch):
    monkeypatch.setattr(report_local, "LEARN_EPISODES", 3)
    monkeypatch.setattr(report_local, "LEARN_STEPS", 120)
    monkeypatch.setattr(report_local, "ENV_RATES", (("state", None, 20), ("pixels", (64, 48), 10)))
    text = report_local.learning_envs()
    assert text.startswith("## Learning environments")
    assert report_local.learning_envs in report.SECTIONS
    rows = {m.group(1): m.groups() for m in re.finditer(
        r"^\| (\S+) \| (\S+) \| ([\d.]+) \| (\d+) \| ([\d.]+) \| (\d+) \|$", text, re.M)}
    assert {"shaft_shaft", "left_tip_board", "right_tip_board"} <= set(rows)
    for cid in ("shaft_shaft", "left_tip_board", "right_tip_board"):
        assert float(rows[cid][2]) <= 1.0 and rows[cid][3] == "0"  # um, with the QP
    assert float(rows["left_tip_board"][4]) > 1.0  # mm into the board without it
    speeds = re.findall(r"^\| (state|pixels) \| (-|64 x 48) \| (\d+) \| (\d+) \|$", text, re.M)
    assert [(o, sz) for o, sz, *_ in speeds] == [("state", "-"), ("pixels", "64 x 48")]
    assert all(int(one) > 0 and int(two) > 0 for *_, one, two in speeds)
