"""Free text and names from a model file never reach the generated code as code.

A model's ``title`` and file name go into C comments, a Markdown heading and an
HTML comment; its names become parts of C identifiers.  These tests write hostile
files, generate from them and look at what the compiler and a Markdown reader see.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import run_cli
from sdt_sym import ModelError, load_model
from sdt_sym.codegen.emit import VEX_TARGET, c_comment, html_comment, markdown_text, render
from sdt_sym.codegen.lanes import C_ATTRIBUTES
from sdt_sym.model.robot import MAX_NAME, MAX_TITLE

PLANAR = (Path(__file__).parents[2] / "sdt_sym" / "models" / "planar_2r.toml").read_text()
ORIGINAL_TITLE = 'title = "Planar 2R arm, uniform links (textbook closed forms)"'

# A title that closes the comment, declares a constructor that runs at load time
# and opens a new comment to swallow the rest of the line.
HOSTILE_TITLE = ('x */ __attribute__((constructor)) static void evil_ctor(void) '
                 '{ __builtin_trap(); } /* ??/')


def model_file(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def with_title(title: str) -> str:
    assert ORIGINAL_TITLE in PLANAR
    escaped = "".join(c if " " <= c <= "~" and c not in '"\\' else f"\\u{ord(c):04x}" for c in title)
    return PLANAR.replace(ORIGINAL_TITLE, f'title = "{escaped}"')


def code_without_comments(path: Path) -> str:
    """What the C compiler sees of a file once comments are gone (gcc's own lexer)."""
    proc = subprocess.run(["gcc", "-fpreprocessed", "-dD", "-E", "-P", "-x", "c", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.cc
@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_hostile_title_stays_inside_comments(tmp_path):
    path = model_file(tmp_path, with_title(HOSTILE_TITLE), name="x*!robot.toml")
    files = render(load_model(path))
    out = tmp_path / "out"
    out.mkdir()
    for fn, data in files.items():
        (out / fn).write_bytes(data)
    c_files = [fn for fn in files if fn.endswith((".c", ".h"))]
    assert c_files
    for fn in c_files:
        code = code_without_comments(out / fn)
        for attribute in (*C_ATTRIBUTES, VEX_TARGET):      # the lane kernels' and the clones' own, word for word
            code = code.replace(attribute, "")
        assert "evil_ctor" not in code and "__attribute__" not in code, fn
    # The header with the title compiles cleanly under the contract flags.
    tu = tmp_path / "tu.c"
    tu.write_text('#include "planar_2r_dynamics.h"\nint main(void) { return PLANAR_2R_DOF - 2; }\n')
    proc = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-trigraphs",
                           f"-I{out}", "-c", str(tu), "-o", str(tmp_path / "tu.o")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    # Markdown: no raw HTML from the title, and the HTML comment is not closed early.
    md = files["equations.md"].decode()
    first, heading = md.splitlines()[:2]
    assert first.startswith("<!--") and first.endswith("-->") and first.count("-->") == 1
    assert heading.startswith("# ") and "<" not in heading
    assert re.search(r"(?<!\\)[*_`]", heading) is None, heading


def test_innocent_title_with_comment_close_generates_and_keeps_its_words(tmp_path):
    path = model_file(tmp_path, with_title("Arm */ with <b>bold</b> & stars **"))
    files = render(load_model(path))
    header = files["planar_2r_dynamics.h"].decode()
    line = next(ln for ln in header.splitlines() if "Closed-form dynamics of" in ln)
    assert "*/" not in line.split("/*", 1)[1][:-2] if line.rstrip().endswith("*/") else "*/" not in line
    assert "Arm * / with <b>bold</b> & stars" in line


@pytest.mark.parametrize("text", ["a */ b", "/* x", "??/", "***//**", "é ü \u2028", "-->", "<!--", "a--b"])
def test_escapes_leave_nothing_that_ends_a_comment(text):
    c = c_comment(text)
    assert "*/" not in c and "/*" not in c and "??" not in c
    assert all(" " <= ch <= "~" for ch in c)
    h = html_comment(text)
    assert "--" not in h and "<" not in h and ">" not in h
    m = markdown_text(text + " <script>alert(1)</script> `code` [link](x)")
    assert "<" not in m and ">" not in m
    assert re.search(r"(?<!\\)[`\[\]]", m) is None


@pytest.mark.parametrize("title, fragment", [
    ("two\nlines", "one line of printable text"),
    ("bell\x07", "one line of printable text"),
    ("rtl \u202e override", "one line of printable text"),
    ("x" * (MAX_TITLE + 1), f"at most {MAX_TITLE}"),
])
def test_bad_titles_are_rejected(tmp_path, title, fragment):
    path = model_file(tmp_path, with_title(title))
    with pytest.raises(ModelError) as exc:
        load_model(path)
    assert len(exc.value.problems) == 1 and fragment in exc.value.problems[0]
    assert exc.value.problems[0].startswith(str(path))


@pytest.mark.parametrize("old, new, fragment", [
    ('name = "shoulder"', 'name = "int"', "reserved"),
    ('name = "shoulder"', 'name = "while"', "reserved"),
    ('name = "planar_2r"', 'name = "casadi"', "reserved"),
    ('name = "planar_2r"', 'name = "casadi_s0"', "reserved"),
    ('name = "planar_2r"', 'name = "k__x"', "no '__'"),
    ('name = "tip"', 'name = "tip_"', "no trailing '_'"),
    ('name = "planar_2r"', f'name = "{"r" * (MAX_NAME + 1)}"', f"at most {MAX_NAME}"),
    ('name = "elbow"', f'name = "{"e" * 240}"', f"at most {MAX_NAME}"),
])
def test_bad_names_are_rejected(tmp_path, old, new, fragment):
    assert old in PLANAR
    text = PLANAR.replace(old, new, 1)
    if old == 'name = "elbow"':
        text = text.replace('link = "elbow"', f'link = "{"e" * 240}"')
    path = model_file(tmp_path, text)
    with pytest.raises(ModelError) as exc:
        load_model(path)
    assert any(fragment in line for line in exc.value.problems), exc.value.problems
    assert all(len(line) < 300 for line in exc.value.problems)


@pytest.mark.parametrize("second", ["tip_batch", "tip_work", "tip_n_in", "tip_sparsity_out"])
def test_point_names_that_collide_in_c_exit_2_before_anything_is_written(tmp_path, second):
    text = PLANAR + f'\n[[point]]\nname = "{second}"\nlink = "elbow"\nposition = [0.1, 0.0, 0.0]\n'
    path = model_file(tmp_path, text)
    out = tmp_path / "gen"
    proc = run_cli(["--model", str(path), "--out", str(out), "-q"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{path}: ") and "'point_tip'" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.cc
@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
@pytest.mark.parametrize("name", ["k", "py", "scaled", "in", "np"])
def test_model_names_that_match_template_helpers_compile_and_load(tmp_path, name):
    # The binding's and the engine's file-scope helpers once shared their prefixes
    # with model names like these (k_<function>, py_<function>, scaled_forward_dynamics).
    path = model_file(tmp_path, PLANAR.replace('name = "planar_2r"', f'name = "{name}"'))
    out = tmp_path / "gen"
    proc = run_cli(["--model", str(path), "--out", str(out), "-q"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    # The whole C (dynamics, controller, simulation engine) links into one library ...
    sources = [str(p) for p in sorted(out.glob("*.c")) if not p.name.endswith(("_pyext.c", "_sil.c"))]
    proc = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC", "-shared",
                           *sources, "-o", str(tmp_path / "all.so"), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    # ... and the binding loads and computes.
    code = ("import numpy as np, sdt_sym; d = sdt_sym.load_dynamics(%r, backend='c'); "
            "print(d.inverse_dynamics(np.zeros(2), np.zeros(2), np.zeros(2)))" % str(out))
    env = dict(os.environ, SDT_SYM_CACHE=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
