"""Where the project's assets live: the package data blindgrasp.assets (the repository's assets/
folder), found through importlib.resources so that an installed copy works from any folder."""

from importlib.resources import files
from pathlib import Path

ASSETS = Path(str(files("blindgrasp.assets")))
HAND_XML = ASSETS / "hand.xml"
SCENARIOS = ASSETS / "scenarios"
SWEEPS = ASSETS / "sweeps"
LESSONS = ASSETS / "lessons"
