"""Lessons (issue 21): every built-in lesson plays every chapter through the app's loop, a chapter
always gives the same motion, spectators follow the presenter, and bad lesson files are refused
with the file and the field named."""

import dataclasses

import numpy as np
import pytest

from blindgrasp.app.cli import main
from blindgrasp.app.lesson.format import LessonError, available_lessons, lesson_minutes, load_lesson
from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web.markdown import literal
from blindgrasp.app.web.panel.status import status_text
from blindgrasp.app.web.server import build_app
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import PAGES_GROUP, at_dpr, roundtrip, wait_until
from tests.lesson_driver import headless, play

BUILT_IN = ("attitude", "blind", "mismatch", "position", "squeeze")


def test_the_five_lessons_are_packaged():
    assert tuple(available_lessons()) == BUILT_IN
    for name in BUILT_IN:
        assert 2.0 < lesson_minutes(load_lesson(name)) < 15.0


# Every number a chapter's text or question names, with the page's read-out that shows it when the
# chapter has settled (app/web/panel/readouts.py motion_readout: the Explain tab's mismatch read-out)
# and the tolerance it is held to: (the words in the chapter, the read-out, the value, the tolerance).
NAMED = {
    ("squeeze", 1): [("about 0.5-0.6 N", "f", 0.55, 0.08)],
    ("squeeze", 2): [
        ("about 1.1, 1.0, 1.0 N", "f0", 1.1, 0.08),
        ("about 1.1, 1.0, 1.0 N", "f1", 1.0, 0.08),
        ("about 1.1, 1.0, 1.0 N", "f2", 1.0, 0.08),
        ("by a few millimetres", "moved_mm", 3.0, 2.0),
        ("some 24 degrees", "turned_deg", 24.0, 2.0),
    ],
    ("squeeze", 3): [("about 0.2 N", "f", 0.2, 0.05)],
    ("position", 1): [("a few millimetres apart", "apart_mm", 5.0, 2.0)],
    ("position", 2): [("about 3.2 mm in y", "y_m_moved_mm", 3.2, 0.15), ("1.6 mm in z", "z_m_moved_mm", 1.6, 0.15)],
    ("position", 3): [("several millimetres away", "position_error_mm", 7.0, 3.0)],
    ("attitude", 2): [("R~ vs R~_d is about 0.1 degree", "attitude_error_deg", 0.1, 0.03)],
    ("attitude", 3): [("about 10 degrees from R~_d", "attitude_error_deg", 10.0, 1.0)],
    ("mismatch", 1): [
        ("within about 0.1 degree", "attitude_error_deg", 0.06, 0.04),
        ("about 0.06 degree", "attitude_error_deg", 0.06, 0.015),
        ("turned about 9 degrees in 3 s", "turned_deg", 9.0, 1.0),
    ],
    ("mismatch", 3): [
        ("about 0.014 degree", "attitude_error_deg", 0.014, 0.004),
        ("the same 9 degrees", "turned_deg", 9.0, 1.0),
    ],
    ("blind", 1): [("within about 0.4 mm of x_d", "position_error_mm", 0.4, 0.1)],
    ("blind", 2): [
        ("about 21 mm below x_d", "position_error_mm", 21.0, 1.5),
        ("the object about 24 mm lower", "moved_mm", 24.0, 1.5),
        ("falls to about 0.3 N", "min_f", 0.3, 0.05),
    ],
    ("blind", 3): [("about 1 mm (x_M)", "z_m_sag_mm", 1.0, 0.3), ("2 mm (object)", "moved_mm", 2.0, 0.5)],
}


def named_readout(view) -> dict:
    """The read-outs NAMED refers to, from the page's (motion_readout), with each finger's f_j."""
    from blindgrasp.app.web.panel.readouts import motion_readout

    got = motion_readout(view)
    f = got.pop("f")
    moved = got.pop("x_m_moved_mm")
    return {
        **got,
        **{f"f{j}": f[j] for j in range(3)},
        "min_f": min(f),
        "y_m_moved_mm": moved[1],
        "z_m_moved_mm": moved[2],
        "z_m_sag_mm": -moved[2],
    }


def check_named(name: str, k: int, chapter, view) -> None:
    """Each number the chapter names is in its words and within its tolerance of the page's read-out."""
    from blindgrasp.app.web.panel.readouts import mismatch_markdown

    words = " ".join((chapter.text + " " + chapter.question).split())
    shown = named_readout(view)
    assert "since t = 0" in mismatch_markdown(view)  # (the read-out the page shows them in)
    for phrase, key, value, tolerance in NAMED.get((name, k + 1), ()):
        assert " ".join(phrase.split()) in words, f"{name} {k + 1}: no {phrase!r} in its text"
        values = shown[key] if key != "f" else None
        if key == "f":
            assert all(abs(v - value) <= tolerance for v in (shown["f0"], shown["f1"], shown["f2"])), (name, k, shown)
        else:
            assert abs(values - value) <= tolerance, (
                f"{name} ch. {k + 1}: {phrase!r}: the page shows {key} = {values:.4g}"
            )


@pytest.mark.parametrize("name", BUILT_IN)
def test_every_chapter_runs_end_to_end(name):
    lesson = load_lesson(name)
    loop, player, clock = headless(MujocoBackend())
    player.lesson = lesson
    for k, chapter in enumerate(lesson.chapters):
        play(loop, player, clock, k)
        view = loop.view
        assert view.scenario.name == f"{name}, chapter {k + 1}"
        assert view.status.level in ("ok", "note"), f"chapter {k + 1}: {status_text(view.status)}"
        assert min(view.snapshot.f) > 0.0, f"chapter {k + 1}: a finger let go"
        # Everything the chapter names is in force (the branch's gains once it branched).
        settings, scenario = view.settings, chapter.scenario
        assert settings.terms == scenario.terms and settings.gravity_on == bool(np.any(scenario.gravity_vector))
        branch = [a for a in chapter.actions if a.kind == "branch"]
        gains = scenario.gains.replace(**dict(branch[-1].gains)) if branch else scenario.gains
        assert settings.gains == gains
        assert loop.speed == chapter.speed
        magnify = [a.on for a in chapter.actions if a.kind == "magnify"]
        assert dataclasses.asdict(view.display) == {**chapter.display, **({"magnify": magnify[-1]} if magnify else {})}
        pauses = [a.t for a in chapter.actions if a.kind == "pause"]
        if pauses:
            assert view.t == pytest.approx(pauses[-1], abs=0.0105)
        replays = [a for a in chapter.actions if a.kind == "replay"]
        if replays:  # it ends held at the end of the replay
            assert view.mode == "scrub" and view.shown_t == pytest.approx(replays[-1].until, abs=0.0105)
        if branch:
            assert view.branches == (pytest.approx(branch[-1].t),)
        if chapter.runs:
            assert view.timeline_elapsed is not None or view.t >= scenario.duration - 1e-9
        check_named(name, k, chapter, view)  # every number it names, against the page's read-out


def _states(loop) -> dict:
    """The recorded motion: MuJoCo's whole physical state (float64) and the object's pose. (Not
    the backend's slip monitor at the state's end: it sums per call of step(n), so it depends on
    how the steps were chunked, ~4e-6, while the physics does not.)"""
    import mujoco

    backend = loop.backend
    data = loop.recording.data(names=("t", "state", "x", "R"))
    data["state"] = data["state"][:, : mujoco.mj_stateSize(backend.model, backend._SPEC)]
    return {k: np.asarray(v, dtype=float) for k, v in data.items()}


def test_a_chapter_started_twice_gives_the_same_motion():
    """The tap chapter (a push on the timeline) and the branch chapter, each started twice with
    another chapter and another pace of the wall clock in between: the same states to 1e-9."""
    loop, player, clock = headless(MujocoBackend())
    for name, k in (("blind", 0), ("squeeze", 2)):
        player.lesson = load_lesson(name)
        play(loop, player, clock, k)
        first = _states(loop)
        play(loop, player, clock, 1)  # another chapter between
        play(loop, player, clock, k, wall_step=0.017)  # the wall clock at another pace
        again = _states(loop)
        assert first["t"].shape == again["t"].shape and len(first["t"]) > 100
        for key in first:
            np.testing.assert_allclose(again[key], first[key], rtol=0, atol=1e-9, err_msg=f"{name} {k + 1}: {key}")


@pytest.fixture
def hall():
    """Off loopback (127.0.0.2): a presenter steers, spectators watch; the blind lesson open."""
    application = build_app(
        MujocoBackend(), load_scenario("hold"), host="127.0.0.2", port=0, presenter_key="lecture-42"
    )
    application.lesson.open(load_lesson("blind"))
    application.loop.start()
    yield application
    application.stop()


def _lesson_folder(app, client_id):
    from blindgrasp.app.web.panel.lesson import LessonFolder

    return next(f for f in app.panels[client_id].folders if isinstance(f, LessonFolder))


# Whether an element is in view: inside the page's height and every scrolling ancestor's box.
IN_VIEW = """el => { const r = el.getBoundingClientRect();
    for (let a = el.parentElement; a; a = a.parentElement) {
        if (!/(auto|scroll|hidden)/.test(getComputedStyle(a).overflowY)) continue;
        const b = a.getBoundingClientRect();
        if (r.top < b.top - 1 || r.bottom > b.bottom + 1) return false;
    }
    return r.top >= 0 && r.bottom <= innerHeight && r.height > 0; }"""


@PAGES_GROUP
def test_spectators_follow_the_presenters_next_and_see_each_question(hall, browser, tmp_path):
    """`serve --lesson blind --presenter-key K` off loopback. Headless viewers: a spectator's Next
    changes nothing, the presenter's starts the next chapter for everyone (its text, its gravity).
    A spectator's real 1280x900 page (Chromium) opens on the Lesson tab with the chapter in force,
    follows the presenter's next Next, and shows each chapter's question without a scroll, the
    Presenter folder (its name and key) under the lesson. (Two tests once, each with its page.)"""
    from blindgrasp.app.loop import commands as cmd

    port = hall.server.get_port()
    presenter, spectator = ViserTestClient(port, host="127.0.0.2"), ViserTestClient(port, host="127.0.0.2")
    lesson = hall.lesson.lesson
    try:
        assert spectator.props("Next")["disabled"] is True  # shown disabled
        presenter.send("GuiUpdateMessage", uuid=presenter.gui_uuid("Presenter key"), updates={"value": "lecture-42"})
        presenter.click(presenter.gui_uuid("Become presenter"))
        assert wait_until(lambda: presenter.props("Next")["disabled"] is False)
        ids = {c.client_id for c in hall.server.get_clients().values()}
        assert wait_until(lambda: set(hall.panels) == ids and len(ids) == 2)
        # Which panel is the spectator's: the one that does not steer.
        spectator_id = next(i for i in ids if not hall.access.can_steer(i))
        folder = _lesson_folder(hall, spectator_id)
        assert literal(lesson.chapters[0].title) in folder.text.content  # (as markdown: shown as written)
        # A spectator's Next changes nothing.
        spectator.click(spectator.gui_uuid("Next"))
        assert roundtrip(hall, spectator).scenario.name == "blind, chapter 1" and hall.lesson.index == 0
        # The presenter's Next: the chapter starts for everyone (the scene is shared) and the
        # spectator's page shows its text; the camera turns to its preset on that page too.
        presenter.click(presenter.gui_uuid("Next"))
        chapter = lesson.chapters[1]
        assert wait_until(lambda: hall.loop.view.scenario.name == "blind, chapter 2")
        assert wait_until(lambda: hall.loop.view.settings.gravity_on)  # chapter 2 has gravity
        assert wait_until(lambda: literal(chapter.title) in folder.text.content)
        assert "chapter 2 of 3" in folder.where.content and chapter.question in folder.question.content
        # Paused after each chapter's start: its text is what is looked at here, and a page on a
        # running simulation redraws at the publish rate (software WebGL, taken from the other tests).
        hall.loop.submit(cmd.Pause())
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        try:
            page.set_default_timeout(120_000)
            page.goto(at_dpr(f"http://127.0.0.2:{port}"))
            question = page.locator("p", has_text="Question to the class:")

            def shows(k: int) -> None:  # chapter k's title, and its question in view
                page.get_by_text(lesson.chapters[k].title, exact=True).wait_for()  # (no `settle`: no pixel is judged)
                hall.loop.submit(cmd.Pause())
                question.wait_for()
                assert wait_until(lambda: lesson.chapters[k].question.split()[-1].strip("?") in question.inner_text())
                page.screenshot(path=str(tmp_path / f"question-{k + 1}.png"))
                assert question.evaluate(IN_VIEW), f"chapter {k + 1}: the question at {question.bounding_box()}"

            shows(1)
            presenter.click(presenter.gui_uuid("Next"))
            shows(2)
            assert page.get_by_text("chapter 3 of 3").count() == 1
            assert hall.lesson.index == 2 and hall.loop.view.settings.terms.u_g
            assert hall.loop.view.display.traces is True
            hall.lesson.go(0)
            shows(0)
            assert page.get_by_text("Presenter key", exact=True).count() == 1
            assert page.get_by_text("You are watching as", exact=False).count() == 1
        finally:
            page.close()  # (the session's browser goes on)
    finally:
        presenter.close()
        spectator.close()


BAD = [
    ('name = "x"\ntitle = "t"\ncolour = 1\n[[chapter]]\ntitle = "a"\ntext = "b"\n', "field 'colour'"),
    ('name = "x"\ntitle = "t"\n', "field 'chapter'"),
    ('name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\n', "field 'chapter[0].text'"),
    ('name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nduration = 1.0\nsped = 2\n', "chapter[0].sped"),
    ('name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\n', "field 'chapter[0].duration'"),
    ('name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "nope"\n', "chapter[0].scenario"),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\ncamera = "Back"\n',
        "chapter[0].camera",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\ndisplay = { glow = true }\n',
        "chapter[0].display.glow",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\ngains = { f_d = -1.0 }\n',
        "chapter[0]: gain f_d",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\n'
        "action = [{ pause = 1.0 }, { run = true }]\n",
        "a run action before the pause",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\n'
        "action = [{ run = true, pause = 1.0 }]\n",
        "chapter[0].action[0]",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\n'
        "action = [{ run = true }, { branch = 1.0, gains = { K_px = 1e9 } }]\n",
        "chapter[0].action[1].gains.K_px",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\n'
        "action = [{ run = true }, { replay = [0.0, 1.0], speed = 4.0 }, { replay = [0.0, 0.01] }]\n",
        "chapter[0].action[2].replay",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\n'
        "action = [{ tap = [99.0, 0.0, 0.0], t = 0.5 }]\n",
        "disturbance[0].force[0]",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\n'
        "action = [{ tap = [1.0, 0.0, 0.0] }]\n",
        "chapter[0].action[0].t",
    ),
    (
        'name = "x"\ntitle = "t"\n[[chapter]]\ntitle = "a"\ntext = "b"\nscenario = "hold"\ntitle = "again"\n',
        "not valid TOML",
    ),
]


@pytest.mark.parametrize("text, field", BAD)
def test_a_bad_lesson_file_names_the_file_and_the_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(LessonError) as caught:
        load_lesson(path)
    message = str(caught.value)
    assert message.startswith(str(path)) and field in message, message


def test_serve_refuses_an_unknown_lesson_before_starting(capsys):
    assert main(["serve", "--lesson", "nope", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "known lessons: attitude, blind, mismatch, position, squeeze" in err
