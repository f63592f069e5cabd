"""sdt-gen from the command line: exit codes, one-line errors, output left intact."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import run_cli, sdt_gen
from sdt_sym.codegen import emit
from sdt_sym.codegen.emit import OutputError, render, write_output
from sdt_sym.model.robot import ModelError

BAD = Path(__file__).parents[1] / "bad_models"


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


# ------------------------------------------------------------------ one line, the documented exit code
def one_line(proc, code: int) -> str:
    """The single stderr line of a run that must fail with ``code``, without a traceback."""
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.fixture
def paths(tmp_path):
    (tmp_path / "folder").mkdir()
    (tmp_path / "folder.urdf").mkdir()
    (tmp_path / "afile").write_text("keep")
    return tmp_path


@pytest.mark.parametrize("args, message", [
    (["trajectory", "--csv", "folder"], "--csv folder: is a folder, not a file"),
    (["trajectory", "--csv", "nosuch/q.csv"], "--csv nosuch/q.csv: the folder nosuch does not exist"),
    (["trajectory", "--csv", "afile/q.csv"], "--csv afile/q.csv: a part of the path is a file, not a folder"),
    (["trajectory", "--plot", "folder"], "--plot folder: the file name must end in .png"),
    (["trajectory", "--plot", "fig.pdf"], "--plot fig.pdf: the file name must end in .png"),
    (["trajectory", "--csv", "x.png", "--plot", "x.png"], "--plot x.png: is the --csv file too"),
    (["tune", "--json", "folder"], "--json folder: is a folder, not a file"),
    (["sil", "--csv", "nosuch/e.csv"], "--csv nosuch/e.csv: the folder nosuch does not exist"),
    (["simulate", "--json", "folder"], "--json folder: is a folder, not a file"),
    (["simulate", "--out", "afile"], "--out afile: is a file, not a folder"),
    (["report", "--out", "afile/rep"], "--out afile/rep: afile is a file, not a folder"),
    (["export", "--urdf", "folder.urdf"], "--urdf folder.urdf: is a folder, not a file"),
    (["export", "--urdf", "arm.txt"], "--urdf arm.txt: the file name must end in .urdf"),
    (["export", "--urdf", "afile.urdf", "--actuators", "afile.actuators.toml"], "is the --actuators file"),
])
def test_bad_output_path_is_one_line_before_any_work(paths, args, message):
    if "--actuators" in args:
        (paths / "afile.actuators.toml").write_text("keep")
    before = sorted(p.name for p in paths.iterdir())
    line = one_line(sdt_gen(*args, cwd=paths), 2)
    assert line.startswith("sdt-gen: ") and message in line, line
    assert sorted(p.name for p in paths.iterdir()) == before            # nothing written, no temporary left
    assert (paths / "afile").read_text() == "keep"


def test_output_that_is_an_input_file_is_refused(tmp_path):
    motion = tmp_path / "m.toml"
    motion.write_text("not even TOML")
    line = one_line(sdt_gen("trajectory", "--motion", str(motion), "--csv", str(motion), cwd=tmp_path), 2)
    assert line == f"sdt-gen: --csv {motion}: is the --motion file, which would be overwritten"
    assert motion.read_text() == "not even TOML"


@pytest.mark.parametrize("option", ["--model", "--motion", "--actuators"])
@pytest.mark.parametrize("kind", ["fifo", "device", "huge"])
def test_input_that_is_a_pipe_a_device_or_huge_is_refused_unread(tmp_path, option, kind):
    from sdt_sym.model.robot import MAX_FILE_BYTES

    what = {"--model": "model file", "--motion": "motion file", "--actuators": "side file"}[option]
    if kind == "fifo":                 # reading would wait for a writer for ever
        path = tmp_path / "in.toml"
        os.mkfifo(path)
        message = f"the {what} is a FIFO; only a regular file is read"
    elif kind == "device":             # /dev/zero would never end; /dev/null stands in for it harmlessly
        path = Path(os.devnull)
        message = f"the {what} is a device; only a regular file is read"
    else:
        path = tmp_path / "in.toml"
        with path.open("wb") as fh:
            fh.truncate(MAX_FILE_BYTES + 1)                  # sparse: nothing is read
        message = f"the {what} is {MAX_FILE_BYTES + 1} bytes; at most {MAX_FILE_BYTES} are read"
    command = ["trajectory"] if option == "--motion" else ["generate", "--no-compile"]
    proc = subprocess.run([sys.executable, "-m", "sdt_sym", *command, option, str(path)], capture_output=True,
                          text=True, cwd=tmp_path, timeout=120, env=dict(os.environ, PYTHONWARNINGS="ignore"))
    assert one_line(proc, 2) == f"sdt-gen: {option} {path}: {message}"


def test_the_cli_refuses_an_input_in_its_readers_words(tmp_path):
    """The CLI's check before any work and the reader's own give the same reason."""
    from sdt_sym.model.robot import MAX_FILE_BYTES, ModelError, load_model

    path = tmp_path / "big.toml"
    with path.open("wb") as fh:
        fh.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(ModelError) as exc:
        load_model(path)
    cli = one_line(sdt_gen("generate", "--no-compile", "--model", str(path), cwd=tmp_path), 2)
    assert cli.split(": ", 2)[2] == exc.value.problems[0].split(": ", 1)[1]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        line = one_line(sdt_gen("tune", "--json", "ro/t.json", cwd=tmp_path), 2)
    finally:
        ro.chmod(0o755)
    assert line.startswith("sdt-gen: --json ro/t.json: cannot write in the folder ro (")
    assert list(ro.iterdir()) == []


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc, where not even root creates files")
def test_folder_nobody_can_write_is_refused(tmp_path):
    line = one_line(sdt_gen("trajectory", "--csv", "/proc/q.csv", cwd=tmp_path), 2)
    assert line.startswith("sdt-gen: --csv /proc/q.csv: cannot write in the folder /proc (")


# ------------------------------------------------------------------ no C compiler: exit 3, one line
def no_compiler_env(tmp_path, how: str) -> dict:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    env.pop("CC", None)
    if how == "CC":
        env["CC"] = str(tmp_path / "nonexistent-cc")
    else:                                        # a PATH with python only: no cc, no gcc
        bin_ = tmp_path / "bin"
        bin_.mkdir()
        (bin_ / "python").symlink_to(sys.executable)
        env["PATH"] = str(bin_)
    return env


@pytest.mark.parametrize("how", ["CC", "PATH"])
@pytest.mark.parametrize("command", [["simulate", "--scenario", "nominal", "--out", "sim"], ["report", "--out", "rep"],
                                     ["sil"]])
def test_commands_that_run_compiled_c_exit_3_without_a_compiler(tmp_path, command, how):
    env = no_compiler_env(tmp_path, how)
    proc = subprocess.run([sys.executable, "-m", "sdt_sym", *command], capture_output=True, text=True, cwd=tmp_path,
                          env=env)
    line = one_line(proc, 3)
    assert line.startswith("sdt-gen: ") and ("nonexistent-cc" in line if how == "CC" else "no C compiler" in line)
    assert not (tmp_path / "sim").exists() and not (tmp_path / "rep").exists()


# ------------------------------------------------------------------ numbers: range-checked, never wrapped
@pytest.mark.parametrize("args, message", [
    (["sil", "--substeps", "4294967301"], "--substeps must be <= 1000, not 4294967301"),    # was run with 5
    (["simulate", "--substeps", "4294967297"], "--substeps must be <= 1000, not 4294967297"),
    (["sil", "--substeps", "2.5"], "--substeps must be an integer, not 2.5"),
    (["sil", "--substeps", "9" * 5000], "--substeps must be an integer, not '" + "9" * 80 + "...'"),
    (["simulate", "--plant", "nonlinear", "--mass-scale", "nan"], "--mass-scale must be a finite number, not nan"),
    (["simulate", "--plant", "nonlinear", "--mass-scale", "inf"], "--mass-scale must be a finite number, not inf"),
    (["simulate", "--plant", "nonlinear", "--mass-scale", "0"], "--mass-scale must be positive, not 0"),
    (["simulate", "--plant", "nonlinear", "--mass-scale", "1e6"], "--mass-scale must be <= 100, not 1e6"),
    (["simulate", "--plant", "nonlinear", "--encoder-counts", "-5"], "--encoder-counts must be >= 0, not -5"),
    (["simulate", "--plant", "nonlinear", "--encoder-counts", "inf"],
     "--encoder-counts must be a finite number, not inf"),
    (["simulate", "--plant", "nonlinear", "--encoder-counts", "1e10"],
     "--encoder-counts must be <= 4294967296, not 1e10"),
    (["simulate", "--encoder-counts", "many"], "--encoder-counts must be a number, not many"),
])
def test_numeric_options_are_range_checked(tmp_path, args, message):
    assert one_line(sdt_gen(*args, "--out", "sim", cwd=tmp_path) if args[0] == "simulate"
                    else sdt_gen(*args, cwd=tmp_path), 2) == f"sdt-gen: {message}"
    assert not (tmp_path / "sim").exists()


def test_option_types_accept_their_bounds_and_nothing_past_them():
    import argparse

    from sdt_sym import cli

    substeps = cli.int_in(*cli.SUBSTEPS)
    assert substeps("1") == 1 and substeps("1000") == 1000 and substeps(" 7 ") == 7
    scale = cli.float_in(0.0, cli.MASS_SCALE_MAX, lo_open=True)
    assert scale("1e-9") == 1e-9 and scale("100") == 100.0
    counts = cli.float_in(0.0, cli.ENCODER_COUNTS_MAX)
    assert counts("0") == 0.0 and counts("4294967296") == 2.0 ** 32
    for parse, text in [(substeps, "0"), (substeps, "1001"), (substeps, "-1"), (scale, "-0.0"), (scale, "100.001"),
                        (scale, "-inf"), (counts, "-1e-300"), (counts, "4294967297"), (counts, "NaN")]:
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)


# ------------------------------------------------------------------ did you mean
@pytest.mark.parametrize("args, message", [
    (["simulte"], "sdt-gen: simulte is not a command (did you mean 'simulate'?); the commands are generate, "),
    (["trajectroy", "--csv", "q.csv"], "(did you mean 'trajectory'?)"),
    (["robot.toml"], "(to use it as the model: --model robot.toml)"),
    (["-q", "simulte"], "unexpected argument simulte for `sdt-gen generate` (did you mean 'simulate', which goes"),
    (["--modle", "sdt"], "sdt-gen: unknown option --modle (did you mean --model?) for `sdt-gen generate`"),
    (["trajectory", "--scenarion", "nominal"], "unknown option --scenarion (did you mean --scenario?)"),
    (["--scenario", "nominal"], "--scenario is an option of trajectory, tune, sil, simulate"),
    (["trajectory", "--scenario", "nominl"], "sdt-gen: --scenario 'nominl' is not one of nominal, vel_x20, acc_x50 "
                                             "(did you mean 'nominal'?)"),
    (["simulate", "--scenario", "nominal", "vel_x2"], "(did you mean 'vel_x20'?)"),
    (["tune", "--rule", "everwhere"], "(did you mean 'everywhere'?)"),
    (["--closed-form", "alway"], "(did you mean 'always'?)"),
    (["trajectory", "--motion", "typicl"], "typicl: no such bundled motion; bundled are typical (did you mean "
                                           "'typical'?)"),
    (["trajectory", "--model", "sdtt"], "sdtt: no such bundled model; bundled are arm7, planar_2r, puma560, sdt "
                                        "(did you mean 'sdt'?)"),
    (["export"], "sdt-gen: the following arguments are required: --urdf (see `sdt-gen export --help`)"),
])
def test_misspellings_get_one_line_with_did_you_mean(tmp_path, args, message):
    proc = sdt_gen(*args, cwd=tmp_path)
    assert message in one_line(proc, 2)
    assert proc.stdout == "" and list(tmp_path.iterdir()) == []          # nothing ran: no generated/, no q.csv


# ------------------------------------------------------------------ the guard in main()
def run_main(monkeypatch, capsys, exc, env=None):
    from sdt_sym import cli

    def boom(args):
        raise exc
    monkeypatch.setattr(cli, "cmd_export", boom)
    for k, v in (env or {}).items():
        monkeypatch.setenv(k, v)
    code = cli.main(["export", "--urdf", "a.urdf"])
    return code, capsys.readouterr().err


@pytest.mark.parametrize("exc, code, line", [
    (PermissionError(13, "Permission denied", "out/a.urdf"), 2, "sdt-gen: out/a.urdf: Permission denied"),
    (OSError(28, "No space left on device"), 2, "sdt-gen: No space left on device"),
    (ValueError("a.urdf: first line\nsecond line"), 2, "sdt-gen: a.urdf: first line | second line"),
    (ModelError(["m.toml: joint 'a': bad", "m.toml: joint 'b': bad"]), 2,
     "m.toml: joint 'a': bad\nm.toml: joint 'b': bad"),
])
def test_expected_failures_are_one_line_each(monkeypatch, capsys, tmp_path, exc, code, line):
    monkeypatch.chdir(tmp_path)
    got, err = run_main(monkeypatch, capsys, exc)
    assert got == code and err == line + "\n"


def test_build_and_simulation_errors_have_their_codes(monkeypatch, capsys, tmp_path):
    from sdt_sym.runtime.build import BuildError
    from sdt_sym.runtime.engine import SimulationError
    from sdt_sym.runtime.loader import GeneratedCodeError

    monkeypatch.chdir(tmp_path)
    for exc, code in [(BuildError("gcc ... failed: x.c:1: error"), 3), (SimulationError("diverged at t = 1 s"), 2),
                      (GeneratedCodeError("generated/sdt/x.c: changed since generation"), 2)]:
        got, err = run_main(monkeypatch, capsys, exc)
        assert (got, err) == (code, f"sdt-gen: {exc}\n")


def test_unexpected_exception_is_one_line_with_a_hint_and_traceback_on_request(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SDT_SYM_DEBUG", raising=False)
    code, err = run_main(monkeypatch, capsys, ZeroDivisionError("division by zero"))
    assert code == 4 and err == ("sdt-gen: internal error: ZeroDivisionError: division by zero; please report it "
                                 "with the command line (SDT_SYM_DEBUG=1 prints the traceback)\n")
    code, err = run_main(monkeypatch, capsys, ZeroDivisionError("division by zero"), {"SDT_SYM_DEBUG": "1"})
    assert code == 4 and "Traceback (most recent call last)" in err and err.endswith("SDT_SYM_DEBUG=1 prints the "
                                                                                     "traceback)\n")


def test_main_returns_the_code_of_a_bad_option_and_of_an_interrupt(monkeypatch, capsys, tmp_path):
    from sdt_sym import cli

    monkeypatch.chdir(tmp_path)
    assert cli.main(["sil", "--substeps", "0"]) == 2                  # returned, not raised as SystemExit
    assert capsys.readouterr().err == "sdt-gen: --substeps must be >= 1\n"
    assert cli.main(["tune", "--help"]) == 0 and "--rule" in capsys.readouterr().out
    code, err = run_main(monkeypatch, capsys, KeyboardInterrupt())
    assert (code, err) == (130, "sdt-gen: interrupted\n")


def test_warnings_are_one_line(monkeypatch, capsys, tmp_path):
    import warnings

    from sdt_sym import cli

    def warn(args):
        warnings.warn("sdt: no C compiler found;\n  using the CasADi functions", UserWarning)
        return 0
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli, "cmd_export", warn)
    assert cli.main(["export", "--urdf", "a.urdf"]) == 0
    assert capsys.readouterr().err == "sdt-gen: warning: sdt: no C compiler found; | using the CasADi functions\n"


# ------------------------------------------------------------------ atomic_write
def test_trajectory_csv_through_a_link_keeps_the_link(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old")
    (tmp_path / "q.csv").symlink_to(real)
    proc = sdt_gen("trajectory", "--csv", "q.csv", "-q", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert (tmp_path / "q.csv").is_symlink()
    assert real.read_text().startswith("t_s,q_planetary_rad,q_yaw_rad,q_roll_rad,q_pitch_rad,qd_planetary_rad_s,")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.csv", "real.csv"]


def test_atomic_write_keeps_links_modes_and_refuses_folders(tmp_path):
    from sdt_sym.files import atomic_write

    real = tmp_path / "real.csv"
    real.write_text("old")
    real.chmod(0o600)
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    atomic_write(link, "new")
    assert link.is_symlink() and real.read_text() == "new" and (real.stat().st_mode & 0o777) == 0o600
    (tmp_path / "dir").mkdir()
    with pytest.raises(IsADirectoryError) as err:
        atomic_write(tmp_path / "dir", "x")
    assert err.value.filename == str(tmp_path / "dir")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "link.csv", "real.csv"]      # no temporary left


def test_atomic_write_to_a_pipe_writes_in_place_and_never_waits_for_a_reader(tmp_path):
    import errno

    from sdt_sym.files import atomic_write

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OSError) as err:                     # nobody reads: an error at once, not a hang
        atomic_write(fifo, "x")
    assert err.value.errno == errno.ENXIO and err.value.filename == str(fifo)
    fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)         # a reader, as `--csv >(consumer)` gives
    try:
        atomic_write(fifo, "t,q\n" * 10000)                  # 40 kB: fits the pipe's buffer, so no thread
        chunks = []
        while chunk := os.read(fd, 65536):                   # until the end the writer's close gives
            chunks.append(chunk)
    finally:
        os.close(fd)
    assert b"".join(chunks) == b"t,q\n" * 10000 and fifo.is_fifo()
