"""The project's exception hierarchy: every error blindgrasp raises on purpose is a BlindgraspError."""


class BlindgraspError(Exception):
    """Base class of every error the project raises on purpose."""


class DegenerateGraspError(BlindgraspError, ValueError):
    """The fingertip centres are collinear or coincident: the virtual frame (19)-(21) is undefined."""


class ConfigError(BlindgraspError, ValueError):
    """A gain, target, scenario field or flag is out of its stated range."""
