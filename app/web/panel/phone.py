"""The panel on a phone: viser's own mobile layout, made to fit the screen.

Below Mantine's `xs` breakpoint (36em, a 390 px phone) viser 1.1.1 shows the panel as a bottom
sheet (client/src/ControlPanel/BottomPanel.tsx) that its top bar collapses and opens; but the
sheet is a fixed 20em wide at the right, so on a 390 px screen it leaves a strip of scene on its
left and cuts the panel's wide lines (the legend) at the right edge. This style sheet, shown in
every panel, makes the sheet the screen's width and lets the legend wrap. It selects the sheet by
its inline style (`max-height: 60%`, `width: 20em`): check those in BottomPanel.tsx when viser
is updated (app/web/viser_private.py names the pinned version).
"""

from __future__ import annotations

PHONE_WIDTH = "36em"  # Mantine's xs breakpoint: viser's mobile layout below it

PHONE_CSS = f"""<style>
@media (max-width: {PHONE_WIDTH}) {{
  div.mantine-Paper-root[style*="max-height: 60%"],
  div.mantine-Paper-root[style*="max-height: 60%"] div[style^="width: 20em"] {{ width: 100vw !important; }}
  div.mantine-Paper-root[style*="max-height: 60%"] span[style*="white-space:nowrap"] {{
    white-space: normal !important;
  }}
}}
</style>"""


def add_phone_style(gui) -> None:
    """The style sheet above, as an (invisible) element of this viewer's panel."""
    gui.add_html(PHONE_CSS)
