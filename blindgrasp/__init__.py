"""blindgrasp: see, teach and study blind dexterous manipulation (Tahara, Arimoto & Yoshida, ICRA 2010).

The packages: ``blindgrasp.control`` (the blind controller: pure math on q and q_dot),
``blindgrasp.sim`` (the backends, scenarios, runs and studies), ``blindgrasp.app`` (the command
line and the web app), ``blindgrasp.assets`` (the model, scenarios, sweeps, lessons). An install
holds them inside this package; a clone keeps them in its folders control/, sim/, app/ and
assets/, beside this one, and so does a checkout that was never installed.
"""

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

# A clone: the subpackages are the folders beside this one (an install has them inside it).
_here = Path(__file__).resolve().parent
if not (_here / "control").is_dir() and (_here.parent / "control" / "__init__.py").is_file():
    __path__.append(str(_here.parent))

from blindgrasp.compiled import use_source_keyed_cache  # noqa: E402

use_source_keyed_cache()  # numba's cache for our compiled functions, before any is defined

try:
    __version__ = version("blindgrasp")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

# The Python API (app/api.py), imported on first use so that `import blindgrasp` stays light.
__all__ = ["run", "sweep", "start_app", "serve_for", "load", "render_video", "__version__"]


def __getattr__(name: str):
    """`blindgrasp.run`, `.sweep`, `.start_app`, `.serve_for`, `.load`, `.render_video`: the Python API
    (app/api.py; the docs' Python API page), imported on first use."""
    if name in __all__:
        from blindgrasp.app import api

        return getattr(api, name)
    raise AttributeError(f"module 'blindgrasp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
