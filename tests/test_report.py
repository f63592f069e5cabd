"""`sdt-gen report`: one Markdown and one HTML document with the paper's values beside ours."""
from __future__ import annotations

import json
import re

import numpy as np

import pytest

from conftest import run_cli
from sdt_sym.runtime.build import compiler
from sdt_sym.control.tuning import PAPER_TABLE1

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    proc = run_cli(["report", "--out", "rep", "-q"], tmp)
    assert proc.returncode == 0, proc.stderr
    out = tmp / "rep"
    return out, (out / "report.md").read_text(), (out / "report.html").read_text(), \
        json.loads((out / "report.json").read_text())


def test_report_has_table1_beside_the_paper(report):
    out, md, html, data = report
    for k, (row, paper) in enumerate(zip(data["tuning"]["joints"], PAPER_TABLE1), 1):
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {k} | {row['name']} |"))
        assert f"{row['jeff_max']:.5g} [{paper['jeff_max']:.5g}]" in line
        assert f"[{paper['kp']:.3g}]" in line and f"[{paper['kd']:.4g}]" in line
        assert abs(row["jeff_max"] / paper["jeff_max"] - 1) < 0.01          # the 1 %


def test_report_figures_are_embedded_and_linked(report):
    out, md, html, data = report
    pngs = sorted(p.name for p in (out / "figures").glob("*.png"))
    for fig in ("fig2_nominal", "fig5", "fig6", "fig_nominal", "fig_vel_x20", "fig_acc_x50", "structural"):
        assert f"{fig}.png" in pngs
    assert html.count("data:image/png;base64,") == len(pngs)
    assert sorted(re.findall(r"\(figures/([\w.]+\.png)\)", md)) == pngs
    assert "<table>" in html and "<strong>Slow motion (nominal): reproduced.</strong>" in html


def test_report_states_findings_with_its_numbers(report):
    out, md, html, data = report
    nom = data["findings"]["nominal"]
    dev = max(abs(r - 1) for r in nom["ratio_max"])
    assert f"CTC's max error is within {100 * dev:.1f} % of PD's on every joint" in md
    vel = data["findings"]["vel_x20"]
    assert f"{min(vel['ratio_max']):.2f} to {max(vel['ratio_max']):.2f} times smaller than PD's" in md
    joints = [j["name"] for j in data["tuning"]["joints"]]
    for name, f in data["findings"].items():
        assert ", ".join(f"{j} {r:.3f}" for j, r in zip(joints, f["ratio_max"])) in md, name


def test_report_bad_model_writes_nothing(tmp_path):
    (tmp_path / "m.toml").write_text("name = 'x'\n")
    proc = run_cli(["report", "--model", "m.toml", "--out", "rep"], tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert not (tmp_path / "rep").exists()


def test_report_needs_omega_r(tmp_path):
    proc = run_cli(["report", "--model", "puma560", "--out", "rep"], tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().endswith("[structure] lowest_natural_frequency is needed for the report")
    assert not (tmp_path / "rep").exists()


@pytest.fixture(scope="module")
def sdt_runs():
    from sdt_sym import load_dynamics, load_model
    from sdt_sym.model.motion import load_motion

    m = load_model("sdt")
    return m, load_dynamics("sdt"), load_motion("typical", m.joint_names)


def test_report_names_the_torque_the_lti_runs_ask_beyond_the_ratings(report, sdt_runs):
    """The acc_x50 paragraph states every joint whose simulated peak motor torque passes
    its rating, with both numbers, and no joint within its rating."""
    from sdt_sym.control.closedloop import run_scenario

    out, md, html, data = report
    m, dyn, prog = sdt_runs
    res = run_scenario(m, dyn, prog, "acc_x50", plant="lti")
    para = next(ln for ln in md.splitlines() if ln.startswith("The paper: computed torque is compared with PD"))
    for k, j in enumerate(m.joints):
        peak = max(float(np.abs(run.tau_motor[:, k]).max()) for run in res.runs.values())
        rating = j.actuator.rated_torque
        said = f"`{j.name}` up to {peak:.4g} N m against {rating:.4g} N m" in para
        assert said == (peak > rating), j.name
    assert "The LTI plant does not saturate" in para


def test_report_verdict_on_the_heavier_plant_follows_the_simulation(report, sdt_runs):
    """Mass scale 1.1 on vel_x20: whether the report calls the error bounded by the motor
    ratings or says the loop does not hold the motion depends on the simulated settling."""
    from sdt_sym.control.closedloop import run_scenario

    out, md, html, data = report
    m, dyn, prog = sdt_runs
    res = run_scenario(m, dyn, prog, "vel_x20", plant="nonlinear", mass_scale=1.1)
    para = next(ln for ln in md.splitlines() if ln.startswith("With the plant's masses off by 10 %"))
    lost = [key for key, c in res.checks.items() if not c.settled]
    assert lost == ["pd", "ctc", "ctc_full"]          # the planetary drive cannot hold the heavier arm
    assert "does not hold the motion" in para and "set by the motor ratings" not in para
    assert "bounded by the motor ratings" not in md
    for key in lost:
        c = res.checks[key]
        assert f"{c.error_at_stop[0]:.3g} rad off its target when the reference stops and " \
               f"{c.error_after_hold[0]:.3g} rad off 2 s later" in para
    row = next(ln for ln in md.splitlines() if ln.startswith("| 1.1 | vel_x20 | pd |"))
    assert row.rstrip(" |").endswith(f"no ({res.checks['pd'].error_after_hold[0]:.3g} off after 2 s)")
