"""sdt-gen from the command line: exit codes, one-line errors, output left intact."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import run_cli
from sdt_sym.codegen import emit
from sdt_sym.codegen.emit import OutputError, render, write_output

BAD = Path(__file__).parent / "bad_models"


def sdt_gen(*args, cwd):
    return subprocess.run([sys.executable, "-m", "sdt_sym", *args], capture_output=True, text=True, cwd=cwd,
                          env=dict(os.environ, PYTHONWARNINGS="ignore"))


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@pytest.fixture(scope="module")
def existing(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "out"
    write_output(render("planar_2r"), out)
    return out


@pytest.mark.parametrize("bad", ["triangle.toml", "unknown_key.toml", "syntax.toml", "nan_mass.toml"])
def test_broken_model_exits_2_with_one_line_and_leaves_out_alone(bad, existing, tmp_path):
    before = snapshot(existing)
    proc = sdt_gen("--model", str(BAD / bad), "--out", str(existing), cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(str(BAD / bad) + ": "), proc.stderr
    assert "Traceback" not in proc.stderr
    assert snapshot(existing) == before
    assert not [p for p in existing.parent.iterdir() if p.name.startswith(".out.")]


def test_unknown_option_is_bad_input(tmp_path):
    proc = sdt_gen("--modle", "sdt", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_generate_then_check_fresh_then_stale(tmp_path):
    out = tmp_path / "g"
    proc = sdt_gen("--model", "planar_2r", "--out", str(out), "--no-compile", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "sdt-gen: derived planar_2r" in proc.stderr          # progress goes to stderr
    assert proc.stdout == ""
    quiet = sdt_gen("--model", "planar_2r", "--out", str(out), "--no-compile", "-q", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stderr == ""
    ok = sdt_gen("--check", "--model", "planar_2r", "--out", str(out), "-q", cwd=tmp_path)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    text = (out / "planar_2r_dynamics.h").read_text().replace("#define PLANAR_2R_DOF 2", "#define PLANAR_2R_DOF 3")
    (out / "planar_2r_dynamics.h").write_text(text)
    stale = sdt_gen("check", "--model", "planar_2r", "--out", str(out), "-q", cwd=tmp_path)
    assert stale.returncode == 1
    assert "-#define PLANAR_2R_DOF 3" in stale.stdout and "+#define PLANAR_2R_DOF 2" in stale.stdout
    assert "is stale" in stale.stderr


def test_default_output_folder_is_generated_name_and_compiles(tmp_path):
    proc = run_cli(["--model", "planar_2r"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "generated" / "planar_2r" / "manifest.json").is_file()
    assert "compiled in" in proc.stderr
    assert list((tmp_path / "cache").glob("planar_2r-*/_planar_2r_ext*"))


def test_failed_write_leaves_previous_output(existing, monkeypatch):
    before = snapshot(existing)
    files = render("planar_2r")
    files["zz_extra.txt"] = b"new"
    real = Path.write_bytes

    def failing(self, data):
        if self.name == "zz_extra.txt":
            raise OSError(28, "No space left on device")
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", failing)
    with pytest.raises(OSError):
        write_output(files, existing)
    monkeypatch.undo()
    assert snapshot(existing) == before
    assert not [p for p in existing.parent.iterdir() if p.name.startswith(".out.")]


def test_refuses_to_replace_a_folder_it_did_not_write(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(OutputError, match="not a folder written by sdt-gen"):
        write_output(render("planar_2r"), mine)
    assert (mine / "notes.txt").read_text() == "keep me"
    proc = sdt_gen("--model", "planar_2r", "--out", str(mine), cwd=tmp_path)
    assert proc.returncode == 2 and "refusing to replace" in proc.stderr


def test_template_folder_found():
    assert (emit.template_dir() / "dynamics.h.j2").is_file()
