"""Where the project's assets live: the package data blindgrasp.assets (the repository's assets/
folder), found through importlib.resources so that an installed copy works from any folder."""

from importlib.resources import files
from pathlib import Path

ASSETS = Path(str(files("blindgrasp.assets")))
HAND_XML = ASSETS / "hand.xml"
SCENARIOS = ASSETS / "scenarios"
SWEEPS = ASSETS / "sweeps"
LESSONS = ASSETS / "lessons"


def packaged(folder: Path, name_or_path) -> Path:
    """A path as given, else folder/NAME.toml: a scenario, sweep or lesson named by its packaged file.
    Never raises: a name no file can have comes back as folder/NAME.toml, which its loader reports
    as a ConfigError (one line, exit 2) when it cannot open it."""
    path = Path(name_or_path)
    try:
        exists = path.exists()
    except OSError:  # a name longer than the file system allows (ENAMETOOLONG): no file of it here
        exists = False
    if path.suffix == ".toml" or exists or "/" in str(name_or_path):
        return path
    return folder / f"{name_or_path}.toml"


def packaged_names(folder: Path) -> list[str]:
    """The names of the packaged .toml files in folder."""
    return sorted(p.stem for p in folder.glob("*.toml"))
