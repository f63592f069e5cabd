"""The report's motion-cueing section (sdt_sym/report/document.py cueing_section, `sdt-gen report --flight`)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from helpers import run_cli, sdt_gen
from sdt_sym import load_model
from sdt_sym.control.generated import dynamics_for
from sdt_sym.model.flight import Flight
from sdt_sym.report.document import SECTIONS, Document, _md, cueing_runs, cueing_section
from sdt_sym.runtime.build import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")


class _W:
    """The writer moves a section uses, without a commentary."""

    def __init__(self):
        self.doc = Document()

    def h(self, level, key, text):
        self.doc.h(level, text)

    def p(self, key, text):
        self.doc.p(text)

    def fig(self, key, draw, title, caption):
        self.doc.fig(key, draw(title), caption)


def test_cueing_section_states_the_score_and_the_closed_loop():
    model = load_model("sdt")
    dyn = dynamics_for(model)
    t = np.arange(0, 6.0001, 0.05)
    s = np.clip((t - 1.0) / 2.0, 0, 1)
    rate = math.radians(10.0) * (30 * s**2 - 60 * s**3 + 30 * s**4) / 2.0
    fl = Flight(t=t, f_H=np.column_stack([0 * t, 0 * t, -np.ones_like(t)]),
                omega_H=np.column_stack([rate, 0 * t, 0 * t]), title="a roll of 10 deg", name="roll10", source="x.csv")
    cueing = cueing_runs(model, dyn, fl)
    w = _W()
    cueing_section(w, model, cueing)
    md = _md(w.doc.blocks, "figures")
    assert "## Motion cueing: flight roll10" in md
    for c in cueing["score"].channels:
        row = next(line for line in md.splitlines() if line.startswith(f"| {c.label} |"))
        assert f"| {c.rms:.4g} | {c.peak:.4g} |" in row and row.endswith(f"| {100 * c.within:.1f} |")
    assert "The trajectory keeps every joint limit and motor rating." in md
    assert f"{cueing['loop'].status}; max |e|" in md and cueing["loop"].status == "settled"
    assert sorted(w.doc.figs) == ["cueing_perceived_pitch", "cueing_perceived_roll", "cueing_perceived_yaw",
                                  "cueing_specific_force"]
    assert all(png.startswith(b"\x89PNG") for png in w.doc.figs.values())
    assert [name for name, _ in SECTIONS][-1] == "cueing"


def test_report_with_a_bad_flight_is_one_line_and_nothing_written(tmp_path):
    bad = tmp_path / "f.csv"
    bad.write_text("t_s,Gx_H_g\n0,0\n")
    proc = sdt_gen("report", "--flight", str(bad), "--out", "rep", cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 5, proc.stderr    # five missing columns
    assert all(line.startswith(f"{bad}: line 1: missing column '") for line in proc.stderr.splitlines())
    assert not (tmp_path / "rep").exists()


@pytest.mark.slow
def test_report_gains_a_cueing_section_with_a_flight(tmp_path):
    proc = run_cli(["report", "--flight", "leans", "--out", "rep", "-q"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    data = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert "## Motion cueing: flight leans" in md
    assert data["cueing"]["closed_loop"]["status"] == "settled" and data["cueing"]["violations"] == []
    for stem in ("perceived_roll", "perceived_pitch", "perceived_yaw", "specific_force"):
        assert (tmp_path / "rep" / "figures" / f"cueing_{stem}.png").is_file()
