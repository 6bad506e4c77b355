"""The Lesson tab: a lesson chooser, Back / Next / Restart chapter, and the chapter's text.

The lesson and the chapter are the app's (app/lesson/format.py's LessonPlayer), not this viewer's:
only a steering viewer moves through them, and every viewer's tab shows the chapter in force,
its text and question, and turns its camera to the chapter's preset when a chapter starts.
"""

from __future__ import annotations

import viser

from blindgrasp.app.lesson.format import available_lessons, load_lesson
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.markdown import lesson_markdown, literal
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.app.web.panel.camera import set_view
from blindgrasp.app.web.scene import GRASP_CENTRE, VIEWS
from blindgrasp.control.errors import BlindgraspError

NONE = "(none)"


class LessonFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui, player = self.gui, panel.app.lesson
        options = (NONE, *available_lessons())
        current = player.lesson.name if player.lesson else NONE
        with gui.add_folder("Lesson"):
            self.choice = self.steerable(
                gui.add_dropdown(
                    "Lesson", options if current in options else (*options, current), initial_value=current
                )
            )
            self.where = gui.add_markdown("")
            self.back = self.steerable(gui.add_button("Back", icon=viser.Icon.ARROW_LEFT))
            self.next = self.steerable(gui.add_button("Next", icon=viser.Icon.ARROW_RIGHT))
            again = "the chapter from its start: the same motion again"
            self.restart = self.steerable(gui.add_button("Restart chapter", icon=viser.Icon.REFRESH, hint=again))
            self.text = gui.add_markdown("")
            self.question = gui.add_markdown("")
        self._version = None

        for button, move in ((self.back, player.back), (self.next, player.next), (self.restart, player.restart)):
            button.on_click(self._move(move))

        @self.on_change(self.choice)
        async def _(event) -> None:
            shown = player.lesson.name if player.lesson else NONE
            name = self.choice.value
            if name == shown:
                return
            if not panel.allowed(event) or name not in options:  # only the lessons offered
                self.choice.value = shown
                return
            try:
                player.open(None if name == NONE else load_lesson(name))
            except BlindgraspError as exc:
                panel.refuse(str(exc))
                self.choice.value = shown

        self._show()

    def _move(self, move):
        async def clicked(event) -> None:
            if self.panel.allowed(event):  # a spectator's click changes nothing
                move()

        return clicked

    def _show(self) -> None:
        player = self.panel.app.lesson
        self._version = player.version
        lesson, chapter = player.lesson, player.chapter
        name = lesson.name if lesson else NONE
        if self.choice.value != name and name in self.choice.options:
            self.panel.show(self.choice, name)
        if chapter is None:
            self.where.content = "No lesson is open: choose one above (or start with `blindgrasp serve --lesson NAME`)."
            self.text.content = self.question.content = ""
            return
        # From the lesson file: titles shown as written, the text and question as the markdown a lesson
        # means (never raw HTML, links or images: app/web/markdown.py).
        self.where.content = f"**{literal(lesson.title)}** · chapter {player.index + 1} of {len(lesson.chapters)}"
        self.text.content = f"#### {literal(chapter.title)}\n\n{lesson_markdown(chapter.text)}"
        self.question.content = (
            f"**Question to the class:** {lesson_markdown(chapter.question)}" if chapter.question else ""
        )
        if chapter.camera is not None:
            try:
                set_view(self.panel.client.camera, GRASP_CENTRE, VIEWS[chapter.camera])
            except AssertionError:  # the browser has not reported its camera yet
                pass

    def update(self, view: LoopView, shared: Shared) -> None:
        if self.panel.app.lesson.version != self._version:
            self._show()
