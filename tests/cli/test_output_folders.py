"""Output folders sdt-gen owns: generate replaces only its own output for the same model,
compiles before the rename, and simulate / report overwrite only the files they wrote.

Each attack is run against the CLI and must leave every byte of the user's files as it
was, exit 2 (3 for a compiler failure) with one line on stderr, and write nothing.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest

from helpers import needs_cc, sdt_gen
from sdt_sym.codegen.emit import OutputError, check_replaceable, render, write_output
from sdt_sym.model.robot import resolve_model_path
from sdt_sym.files import RECORD, FolderError, check_result_folder, write_result_folder


def tree(folder: Path) -> dict[str, bytes | None]:
    """Every entry under ``folder`` by relative path: file bytes, None for a folder."""
    return {str(p.relative_to(folder)): (None if p.is_dir() else p.read_bytes()) for p in sorted(folder.rglob("*"))}


def one_line_error(proc, code: int, *phrases: str) -> str:
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sdt-gen: "), proc.stderr
    for phrase in phrases:
        assert phrase in lines[0], lines[0]
    assert "Traceback" not in proc.stderr
    return lines[0]


def no_temporaries(folder: Path) -> None:
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".") and (".new-" in p.name or ".old-" in p.name)]


@pytest.fixture(scope="module")
def planar():
    return render("planar_2r")


@pytest.fixture
def generated(tmp_path, planar):
    out = tmp_path / "g"
    write_output(planar, out)
    return out


# ----------------------------------------------------------------------------- generate: foreign folders
def test_web_app_folder_with_a_manifest_is_not_replaced(tmp_path):
    app = tmp_path / "app"
    (app / "src").mkdir(parents=True)
    (app / "manifest.json").write_text('{"name": "my app", "start_url": "/"}\n')
    (app / "src" / "index.js").write_text("console.log('hello')\n")
    before = tree(app)
    proc = sdt_gen("--model", "planar_2r", "--out", str(app), "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "app/manifest.json", "not a manifest written by sdt-gen")
    assert tree(app) == before
    no_temporaries(tmp_path)
    # --force replaces another model's output, never a folder sdt-gen did not write
    proc = sdt_gen("--model", "planar_2r", "--out", str(app), "--no-compile", "--force", cwd=tmp_path)
    one_line_error(proc, 2, "not a manifest written by sdt-gen")
    assert tree(app) == before


def faked(generated: Path, edit) -> dict:
    doc = json.loads((generated / "manifest.json").read_text())
    edit(doc)
    (generated / "manifest.json").write_text(json.dumps(doc))
    return doc


@pytest.mark.parametrize("what, edit, phrase", [
    ("another generator", lambda d: d.update(generator="webpack 5.0"), "its generator is 'webpack 5.0'"),
    ("no generator", lambda d: d.pop("generator"), "its generator is 'None'"),
    ("no model", lambda d: d.pop("model"), "it names no model"),
    ("a file list with a path", lambda d: d["files"].update({"../escape.c": "0" * 64}), "its file list"),
    ("a file list without hashes", lambda d: d.update(files=sorted(d["files"])), "its file list"),
    ("an empty file list", lambda d: d.update(files={}), "its file list"),
])
@pytest.mark.slow
def test_faked_manifest_is_refused(generated, tmp_path, what, edit, phrase):
    faked(generated, edit)
    before = tree(generated)
    for extra in ([], ["--force"]):
        proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", *extra, cwd=tmp_path)
        one_line_error(proc, 2, phrase)
        assert tree(generated) == before, what


def test_manifest_that_is_not_json_or_too_large_is_refused(generated, tmp_path):
    (generated / "manifest.json").write_bytes(b"[" * 100_000)          # nesting past the JSON reader's depth
    before = tree(generated)
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "cannot be read as JSON")
    assert tree(generated) == before
    with open(generated / "manifest.json", "wb") as fh:                 # sparse: no disk, would be 5 MB to read
        fh.truncate(5 << 20)
    with pytest.raises(OutputError, match="larger than 4 MB"):
        check_replaceable(generated, "planar_2r")


def test_file_list_not_matching_the_folder_is_refused(generated, tmp_path):
    """A manifest listing other files than the folder holds, or hashes that do not match."""
    (generated / "index.html").write_text("<html></html>\n")
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", "--force", cwd=tmp_path)
    one_line_error(proc, 2, "g/index.html", "not written by sdt-gen")
    assert (generated / "index.html").read_text() == "<html></html>\n"
    # listing the user's file by name, with a made-up hash or its true one, does not make it sdt-gen's:
    # generate never writes that name, so it never removes it (--force or not)
    for digest in ("0" * 64, hashlib.sha256(b"<html></html>\n").hexdigest()):
        faked(generated, lambda d: d["files"].update({"index.html": digest}))
        before = tree(generated)
        for force in ((), ("--force",)):
            proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", *force, cwd=tmp_path)
            one_line_error(proc, 2, "g/index.html", "not written by sdt-gen")
            assert tree(generated) == before


@pytest.mark.slow
def test_another_models_output_needs_force(generated, tmp_path):
    before = tree(generated)
    proc = sdt_gen("--model", "puma560", "--out", str(generated), "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "model 'planar_2r', not 'puma560'", "--force")
    assert tree(generated) == before
    proc = sdt_gen("--model", "puma560", "--out", str(generated), "--no-compile", "--force", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((generated / "manifest.json").read_text())["model"] == "puma560"
    assert not (generated / "planar_2r_dynamics.c").exists()          # listed by the old manifest: removed
    no_temporaries(tmp_path)


def test_users_file_in_a_generated_folder_is_kept_and_refused(generated, tmp_path):
    (generated / "NOTES.md").write_text("my notes\n")
    (generated / "build").mkdir()
    (generated / "build" / "a.o").write_bytes(b"\x7fELF")
    before = tree(generated)
    for extra in ([], ["--force"]):
        proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", *extra, cwd=tmp_path)
        one_line_error(proc, 2, "g/NOTES.md and 1 more: not written by sdt-gen", "move it out")
        assert tree(generated) == before
    no_temporaries(tmp_path)


def test_edited_generated_file_needs_force(generated, tmp_path, planar):
    header = generated / "planar_2r_dynamics.h"
    header.write_bytes(header.read_bytes() + b"/* my change */\n")
    before = tree(generated)
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "planar_2r_dynamics.h: differs from what sdt-gen wrote", "--force")
    assert tree(generated) == before
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", "--force", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert header.read_bytes() == planar[header.name]


def test_own_output_for_the_same_model_is_replaced(generated, tmp_path, planar):
    (generated / "planar_2r_sil.c").unlink()                  # a listed file gone: nothing of the user's to keep
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", "-q", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert {k: v for k, v in tree(generated).items()} == planar
    no_temporaries(tmp_path)


def test_symlink_and_file_as_out_are_refused(tmp_path, generated):
    link = tmp_path / "link"
    link.symlink_to(generated, target_is_directory=True)
    before = tree(generated)
    proc = sdt_gen("--model", "planar_2r", "--out", str(link), "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "is a symbolic link")
    assert tree(generated) == before and link.is_symlink()
    (tmp_path / "f").write_text("x")
    proc = sdt_gen("--model", "planar_2r", "--out", str(tmp_path / "f"), "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "exists and is not a folder")
    assert (tmp_path / "f").read_text() == "x"


def test_control_characters_in_a_users_file_name_stay_on_one_line(generated, tmp_path):
    (generated / "a\nb").write_text("x")
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "a\\x0ab")
    assert (generated / "a\nb").read_text() == "x"


# ----------------------------------------------------------------------------- generate: the model file
@pytest.mark.slow
def test_model_file_inside_out_survives(tmp_path, planar):
    """--model proj/robot.toml --out proj: refused whatever proj holds, --force or not."""
    proj = tmp_path / "proj"
    proj.mkdir()
    model_text = resolve_model_path("planar_2r")[0].read_bytes()
    (proj / "robot.toml").write_bytes(model_text)
    for extra in ([], ["--force"]):
        proc = sdt_gen("--model", "proj/robot.toml", "--out", "proj", "--no-compile", *extra, cwd=tmp_path)
        one_line_error(proc, 2, "holds proj/robot.toml, which this run reads")
        assert tree(proj) == {"robot.toml": model_text}
    # even with a manifest that lists the model file by its true hash: the model file is never removed
    for fn, data in planar.items():
        (proj / fn).write_bytes(data)
    faked(proj, lambda d: d["files"].update({"robot.toml": hashlib.sha256(model_text).hexdigest()}))
    before = tree(proj)
    for extra in ([], ["--force"]):
        proc = sdt_gen("--model", "proj/robot.toml", "--out", "proj", "--no-compile", *extra, cwd=tmp_path)
        one_line_error(proc, 2, "which this run reads")
        assert tree(proj) == before
    # the model beside its output, not inside it, is fine
    proc = sdt_gen("--model", "proj/robot.toml", "--out", "proj/gen", "--no-compile", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (proj / "robot.toml").read_bytes() == model_text


def test_actuators_side_file_inside_out_survives(tmp_path):
    proj = tmp_path / "proj"
    proj.mkdir()
    export = sdt_gen("export", "--model", "planar_2r", "--urdf", str(tmp_path / "arm.urdf"), "-q", cwd=tmp_path)
    assert export.returncode == 0, export.stderr
    shutil.move(tmp_path / "arm.actuators.toml", proj / "side.toml")
    before = tree(proj)
    proc = sdt_gen("--model", "arm.urdf", "--actuators", "proj/side.toml", "--out", "proj", "--no-compile",
                   "--force", cwd=tmp_path)
    one_line_error(proc, 2, "holds proj/side.toml, which this run reads")
    assert tree(proj) == before


# ----------------------------------------------------------------------------- generate: compile first
@pytest.mark.slow
@needs_cc
def test_compiler_failure_leaves_the_old_output_byte_identical(generated, tmp_path):
    cc = tmp_path / "failing-cc"
    cc.write_text("#!/bin/sh\nif [ \"$1\" = --version ]; then echo failing-cc 1.0; exit 0; fi\n"
                  "echo 'failing-cc: internal compiler error' >&2\nexit 1\n")
    cc.chmod(0o755)
    # the new output differs from the old (another model), so a swap would show
    proc = sdt_gen("--model", "puma560", "--out", str(generated), "--force", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    before = tree(generated)
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--force", "-q", cwd=tmp_path, CC=str(cc))
    line = one_line_error(proc, 3, "internal compiler error", "the previous output is left as it was")
    assert ".new-" not in line                                  # the message names --out, not the temporary folder
    assert tree(generated) == before
    no_temporaries(tmp_path)
    # a new folder is not created either
    proc = sdt_gen("--model", "planar_2r", "--out", str(tmp_path / "fresh" / "g"), "-q", cwd=tmp_path, CC=str(cc))
    one_line_error(proc, 3)
    assert not (tmp_path / "fresh").exists()
    # --no-compile does not call the compiler at all
    proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--force", "--no-compile", "-q", cwd=tmp_path,
                   CC=str(cc))
    assert proc.returncode == 0, proc.stderr


@needs_cc
def test_generated_source_that_fails_to_compile_leaves_the_old_output(generated, planar):
    files = dict(planar)
    files["planar_2r_dynamics.c"] = planar["planar_2r_dynamics.c"] + b"\nint broken(void) { return }\n"
    doc = json.loads(files["manifest.json"])
    doc["files"]["planar_2r_dynamics.c"] = hashlib.sha256(files["planar_2r_dynamics.c"]).hexdigest()
    files["manifest.json"] = json.dumps(doc).encode()
    before = tree(generated)
    from sdt_sym.runtime.build import BuildError, build_extension

    with pytest.raises(BuildError, match="error"):
        write_output(files, generated, build=lambda tmp: build_extension(tmp, "planar_2r"))
    assert tree(generated) == before
    no_temporaries(generated.parent)


@needs_cc
def test_compiling_in_the_temporary_folder_gives_the_cached_library(tmp_path):
    from sdt_sym.runtime.build import build_extension

    seen = []
    out = tmp_path / "g"
    write_output(render("planar_2r"), out, build=lambda tmp: seen.append(build_extension(tmp, "planar_2r")))
    assert seen and build_extension(out, "planar_2r") == seen[0]        # same content, same cached library


# ----------------------------------------------------------------------------- simulate / report folders
def test_result_folder_writes_new_files_and_records_them(tmp_path):
    folder = tmp_path / "r"
    write_result_folder(folder, {"a.csv": "1\n", "figures/b.png": b"png"})
    record = json.loads((folder / RECORD).read_text())
    assert record["generator"].startswith("sdt-sym ")
    assert sorted(record["files"]) == ["a.csv", "figures/b.png"]
    write_result_folder(folder, {"a.csv": "2\n"})                        # its own file: overwritten
    assert (folder / "a.csv").read_text() == "2\n"
    assert sorted(json.loads((folder / RECORD).read_text())["files"]) == ["a.csv", "figures/b.png"]


def test_result_folder_never_overwrites_a_users_file_without_force(tmp_path):
    folder = tmp_path / "r"
    folder.mkdir()
    (folder / "a.csv").write_text("mine\n")
    with pytest.raises(FolderError, match="a.csv: exists and was not written by sdt-gen; use --force"):
        write_result_folder(folder, {"new.csv": "1\n", "a.csv": "1\n"})
    assert tree(folder) == {"a.csv": b"mine\n"}                          # checked before anything is written
    write_result_folder(folder, {"a.csv": "1\n"}, force=True)
    assert (folder / "a.csv").read_text() == "1\n"


def test_result_folder_refuses_a_changed_file_and_a_faked_record(tmp_path):
    folder = tmp_path / "r"
    write_result_folder(folder, {"a.csv": "1\n"})
    (folder / "a.csv").write_text("edited\n")
    with pytest.raises(FolderError, match="changed since"):
        check_result_folder(folder, ["a.csv"])
    (folder / "b.csv").write_text("mine\n")
    (folder / RECORD).write_text(json.dumps({"generator": "sdt-sym 0.1.0", "files": {"b.csv": "0" * 64}}))
    with pytest.raises(FolderError, match="changed since"):           # listed, but not with its bytes
        check_result_folder(folder, ["b.csv"])
    (folder / RECORD).write_text(json.dumps({"generator": "other", "files": {"b.csv": "0" * 64}}))
    with pytest.raises(FolderError, match="is not the record"):
        check_result_folder(folder, ["c.csv"])
    (folder / "figures").write_text("a file where a folder goes")
    with pytest.raises(FolderError, match="in the way"):
        check_result_folder(folder, ["figures/x.png"], force=True)


@pytest.mark.slow
@needs_cc
def test_simulate_out_does_not_overwrite_a_users_file(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "nominal.csv").write_text("my own data\n")
    (out / "notes.txt").write_text("notes\n")
    before = tree(out)
    proc = sdt_gen("simulate", "--scenario", "nominal", "--out", "mine", "--json", "s.json", "-q", cwd=tmp_path)
    one_line_error(proc, 2, "mine/nominal.csv: exists and was not written by sdt-gen simulate", "--force")
    assert proc.stdout == ""                                          # refused before the runs
    assert tree(out) == before and not (tmp_path / "s.json").exists()
    # a second run into the folder it wrote is fine; the user's other file stays
    (out / "nominal.csv").unlink()
    for _ in range(2):
        proc = sdt_gen("simulate", "--scenario", "nominal", "--out", "mine", "-q", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    assert (out / "notes.txt").read_text() == "notes\n"
    assert "nominal.csv" in json.loads((out / RECORD).read_text())["files"]
    (out / "nominal.csv").write_text("edited\n")
    proc = sdt_gen("simulate", "--scenario", "nominal", "--out", "mine", "-q", cwd=tmp_path)
    one_line_error(proc, 2, "changed since sdt-gen simulate wrote it")
    assert (out / "nominal.csv").read_text() == "edited\n"
    proc = sdt_gen("simulate", "--scenario", "nominal", "--out", "mine", "-q", "--force", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / "nominal.csv").read_text().startswith("t_s,q_ref_")


@pytest.mark.slow
@needs_cc
def test_report_out_does_not_overwrite_a_users_file(tmp_path):
    out = tmp_path / "rep"
    (out / "figures").mkdir(parents=True)
    (out / "report.md").write_text("# my report\n")
    before = tree(out)
    proc = sdt_gen("report", "--out", "rep", "-q", cwd=tmp_path)
    one_line_error(proc, 2, "rep/report.md: exists and was not written by sdt-gen report", "--force")
    assert proc.stdout == "" and tree(out) == before
    (out / "figures" / "fig5.png").write_bytes(b"my figure")
    (out / "report.md").unlink()
    before = tree(out)
    proc = sdt_gen("report", "--out", "rep", "-q", cwd=tmp_path)      # found once the report is computed
    one_line_error(proc, 2, "rep/figures/fig5.png: exists and was not written by sdt-gen report")
    assert tree(out) == before


def test_out_below_a_file_is_refused_before_any_work(tmp_path):
    (tmp_path / "afile").write_text("x")
    proc = sdt_gen("--model", "planar_2r", "--out", "afile/g", "--no-compile", cwd=tmp_path)
    one_line_error(proc, 2, "afile/g: cannot be made", "is not a folder")
    assert "derived" not in proc.stderr                               # checked before the derivation
    with pytest.raises(FolderError, match="cannot be made"):
        check_result_folder(tmp_path / "afile" / "s", ["nominal.csv"])
    assert (tmp_path / "afile").read_text() == "x"


def test_a_forged_manifest_of_another_model_cannot_have_a_users_file_removed(generated, tmp_path):
    """A user's file named like another model's generated code, listed with its true sha256 by a
    manifest that names that model: only a whole generated folder of another model is replaced."""
    for fn in list(os.listdir(generated)):
        if fn != "manifest.json":
            (generated / fn).unlink()
    mine = b"int main(void) { return 0; }\n"
    (generated / "x_sim.c").write_bytes(mine)
    faked(generated, lambda d: d.update(model="x", files={"x_sim.c": hashlib.sha256(mine).hexdigest()}))
    before = tree(generated)
    for force in ((), ("--force",)):
        proc = sdt_gen("--model", "planar_2r", "--out", str(generated), "--no-compile", *force, cwd=tmp_path)
        one_line_error(proc, 2, "holds files named as model 'x''s generated code but not all of it", "move them out")
        assert tree(generated) == before
