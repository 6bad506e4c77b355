"""Hostile and careless users, round three (issue 35): what the command line writes and reads.

One test per defect, named by its number in the issue: 1 outputs written onto devices, FIFOs and
symlinks, 11 the progress bar's carriage return, 12 names too long for the file system, 14 two
outputs naming one file, 15 an absolute set-point a metre away, 16 a lesson of 10^5 chapters.
Refusals are exit status 2 and one line, before anything runs, with nothing written.
"""

from __future__ import annotations

import io
import os
import stat

import numpy as np
import pytest

from blindgrasp.app.cli import main

HOLD = 'name = "short-hold"\nduration = 0.05\n[[setpoint]]\nt = 0.0\nx_offset = [0.0, 0.0, 0.0]\n'
RUN = ["run", "--scenario", "hold", "--duration", "0.01", "--no-figures"]


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("blindgrasp: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


# -- 1. outputs are regular files ----------------------------------------------------------------------------
def test_35_1_an_output_is_never_a_device_a_fifo_or_a_symlink(tmp_path, capsys):
    """--rrd, --html, --video and --out's own files onto a FIFO, a device, a symlink or a path through a
    symlink: refused (exit 2) before the run, and each is left as it was (the issue: a device node
    became a 937 kB file, a symlink a file)."""
    target = tmp_path / "target.html"
    target.write_text("keep")
    fifo, link, real = tmp_path / "fifo.rrd", tmp_path / "link.html", tmp_path / "real"
    os.mkfifo(fifo)
    link.symlink_to(target)
    real.mkdir()
    (tmp_path / "through").symlink_to(real)
    own = tmp_path / "own"  # an --out whose summary.json is a symlink
    own.mkdir()
    (own / "summary.json").symlink_to(target)
    out = tmp_path / "out"
    cases = [
        (["--rrd", str(fifo)], "is a FIFO"),
        (["--html", str(link)], "is a symlink"),
        (["--rrd", str(tmp_path / "through" / "x.rrd")], "goes through a symlink"),
        (["--video", str(tmp_path / "through" / "x.mp4")], "goes through a symlink"),
    ]
    try:
        os.mknod(tmp_path / "device", 0o644 | stat.S_IFCHR, os.makedev(1, 3))  # as /dev/null is
        cases.append((["--rrd", str(tmp_path / "device")], "is a device"))
    except PermissionError:  # mknod needs CAP_MKNOD (root): the FIFO and the symlinks still run
        pass
    for flags, words in cases:
        assert main([*RUN, "--out", str(out), *flags]) == 2, flags
        assert words in one_line_error(capsys), flags
    for folder, words in ((tmp_path / "through", "is a symlink"), (own, "summary.json there is a symlink")):
        assert main([*RUN, "--out", str(folder)]) == 2
        assert words in one_line_error(capsys)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and link.is_symlink() and (own / "summary.json").is_symlink()
    assert target.read_text() == "keep" and not list(real.iterdir())
    assert not list(out.iterdir()), "something was written"
    if (tmp_path / "device").exists():
        assert stat.S_ISCHR(os.lstat(tmp_path / "device").st_mode)


def test_35_1_a_symlink_made_after_the_check_is_not_replaced(tmp_path, monkeypatch, capsys):
    """The write checks again: a symlink made where an output goes after the command's check (here,
    while the run ran) is refused at the write and left as it is, and so is one made while the
    file itself was being written (the check just before the rename)."""
    from blindgrasp.app import api
    from blindgrasp.sim.output.atomic import OutputError, write_atomic

    target = tmp_path / "target.json"
    target.write_text("keep")
    out = tmp_path / "out"
    real_run = api.run

    def run_then_link(*args, **kwargs):
        result = real_run(*args, **kwargs)
        (out / "summary.json").symlink_to(target)
        return result

    monkeypatch.setattr(api, "run", run_then_link)
    assert main([*RUN, "--out", str(out)]) == 2
    assert "summary.json: is a symlink" in one_line_error(capsys)
    assert (out / "summary.json").is_symlink() and target.read_text() == "keep"

    path = tmp_path / "late.txt"

    def write(tmp):
        tmp.write_text("new")
        path.symlink_to(target)  # made during the write

    with pytest.raises(OutputError, match="is a symlink"):
        write_atomic(path, write)
    assert path.is_symlink() and target.read_text() == "keep" and not list(tmp_path.glob(".*part"))


# -- 14. two outputs, one file -----------------------------------------------------------------------------
def test_35_14_outputs_that_name_one_file_are_refused(tmp_path, capsys):
    """--rrd X --html X (and the same file spelt otherwise), --rrd X.mp4 --video X.mp4, or a file the
    run writes in --out: exit 2 before the run, nothing written."""
    out = tmp_path / "out"
    x = tmp_path / "x.rrd"
    cases = [
        ["--rrd", str(x), "--html", str(x)],
        ["--html", str(tmp_path / "x.html"), "--rrd", str(tmp_path / "sub" / ".." / "x.html")],
        ["--rrd", str(tmp_path / "x.mp4"), "--video", str(tmp_path / "." / "x.mp4")],
        ["--rrd", str(out / "trajectory.npz")],
        ["--video", str(out / "summary.json")],
    ]
    for flags in cases:
        assert main([*RUN, "--out", str(out), *flags]) == 2, flags
        err = one_line_error(capsys)
        assert "names the same file" in err or "the run writes" in err, err
    assert not list(tmp_path.glob("x.*")) and not list(out.iterdir())


# -- 11. the progress bar --------------------------------------------------------------------------------------
def test_35_11_the_progress_bar_keeps_its_carriage_return(tmp_path, capsys):
    """On a terminal the bar redraws itself with \\r: kept, while every other control character, and a
    \\r inside a text (a path's), is still shown escaped."""
    from blindgrasp.app.cli.guard import EscapingStream

    (tmp_path / "hold.toml").write_text(HOLD)
    args = ["run", "--scenario", str(tmp_path / "hold.toml"), "--out", str(tmp_path / "out"), "--no-figures"]
    assert main([*args, "--progress"]) == 0
    err = capsys.readouterr().err
    assert "\rshort-hold on mujoco [" in err and "\\x0d" not in err
    stream = io.StringIO()
    EscapingStream(stream).write("\rbar \x1b[2J a\rb\x07")
    assert stream.getvalue() == "\rbar \\x1b[2J a\\x0db\\x07"
    assert main(["run", "--scenario", str(tmp_path / "a\rb.toml"), "--out", str(tmp_path / "out")]) == 2
    assert "a\\x0db.toml" in one_line_error(capsys)


# -- 12. names too long for the file system ----------------------------------------------------------------
def test_35_12_a_name_of_256_characters_is_one_line_and_exit_2(tmp_path, capsys):
    """ENAMETOOLONG from the name's lookup (control/paths.py) was a traceback and exit 1 in every command
    that takes a name, and a raw OSError from blindgrasp.load."""
    import blindgrasp
    from blindgrasp.app.lesson.format import LessonError, load_lesson
    from blindgrasp.control.errors import ConfigError

    name, out = "a" * 256, str(tmp_path / "out")
    for args in (
        ["run", "--scenario", name, "--out", out],
        ["compare", "--scenario", name, "--out", out],
        ["limits", "--scenario", name, "--out", out, "--workers", "1"],
        ["sweep", name, "--out", out],
        ["serve", "--lesson", name, "--port", "0"],
        ["serve", "--scenario", name, "--port", "0"],
        ["serve", "--study", name, "--port", "0"],
    ):
        assert main(args) == 2, args[0]
        one_line_error(capsys)
    with pytest.raises(ConfigError):
        blindgrasp.load(name)
    lesson = tmp_path / "lesson.toml"
    lesson.write_text(f'name = "l"\ntitle = "t"\n[[chapter]]\ntitle = "c"\ntext = "x"\nscenario = "{name}"\n')
    with pytest.raises(LessonError, match=r"field 'chapter\[0\]\.scenario'"):
        load_lesson(lesson)


# -- 15. an absolute set-point ---------------------------------------------------------------------------
def test_35_15_an_absolute_set_point_is_kept_within_the_offsets_50_mm(tmp_path, kinematics, capsys):
    """x = [..] was accepted up to 1 m away (and then ran into a drop or a divergence), while x_offset
    is limited to 50 mm from x_M(0): x is now limited the same, with the file and the field named."""
    from blindgrasp.sim.scenario import ScenarioError, load_scenario
    from tests.conftest import Q_PAPER

    centre = kinematics.tips(Q_PAPER).x0.mean(axis=0)  # x_M(0) at the paper's keyframe
    path = tmp_path / "far.toml"

    def scenario(x) -> str:
        path.write_text(f'name = "far"\nduration = 0.05\n[[setpoint]]\nt = 0.0\nx = {[float(v) for v in x]}\n')
        return str(path)

    near = centre + [0.04, -0.04, 0.0]
    np.testing.assert_allclose(load_scenario(scenario(near)).setpoints[0].x, near)
    for far in (centre + [0.0, 0.06, 0.0], [0.5, centre[1], centre[2]]):
        with pytest.raises(ScenarioError, match=r"far\.toml: field 'setpoint\[0\]\.x\[[01]\]'.*50 mm"):
            load_scenario(scenario(far))
        assert main(["run", "--scenario", scenario(far), "--out", str(tmp_path / "out")]) == 2
        one_line_error(capsys)


# -- 16. a lesson's size -----------------------------------------------------------------------------------
def test_35_16_a_lesson_has_at_most_200_chapters_and_64_kb_of_text(tmp_path, monkeypatch, capsys):
    """10^5 chapters took 48.5 s to parse: at most 200 chapters and 64 kB of text in them, and a lesson
    file of at most 64 kB, each refused before any chapter (or the file's TOML) is parsed."""
    from blindgrasp.app.lesson import format as lesson_format

    def chapters(n: int, text: str = "x") -> list[dict]:
        return [{"title": f"c{k}", "text": text, "duration": 1.0} for k in range(n)]

    assert len(lesson_format.parse_lesson({"name": "l", "title": "t", "chapter": chapters(200)}).chapters) == 200

    def never(*args):
        raise AssertionError("parsed before the size was checked")

    monkeypatch.setattr(lesson_format, "_chapter", never)
    monkeypatch.setattr(lesson_format, "read_toml", never)
    with pytest.raises(lesson_format.LessonError, match=r"big\.toml: field 'chapter': expected at most 200 chapters"):
        lesson_format.parse_lesson({"name": "l", "title": "t", "chapter": chapters(100_000)}, "big.toml")
    with pytest.raises(lesson_format.LessonError, match=r"field 'chapter': expected at most 65,536 characters"):
        lesson_format.parse_lesson({"name": "l", "title": "t", "chapter": chapters(30, "y" * 3000)}, "big.toml")
    big = tmp_path / "big.toml"
    big.write_text('name = "l"\ntitle = "t"\n' + "[[chapter]]\ntitle = 'c'\ntext = 'x'\nduration = 1.0\n" * 2000)
    for args in (["serve", "--lesson", str(big), "--port", "0"],):
        assert main(args) == 2
        assert "a lesson file is at most 64 kB" in one_line_error(capsys)
