"""Where numba keeps the compiled kernels: a folder named after a hash of the project's sources.

numba's own cache (`cache=True`, beside each module) is invalidated only when the function's own
file changes, not when a compiled function it calls changes in another file: after such an
edit (a `git pull`, say) the old machine code would run. Keying the whole cache to the sources
makes a change of any module the compiled code can depend on start from a fresh cache (an edit
of the command line or the web app does not).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import re
import shutil
from pathlib import Path

from numba.core.caching import CacheImpl, UserProvidedCacheLocator

PACKAGES = ("control", "sim", "app")  # blindgrasp.control, blindgrasp.sim, blindgrasp.app


def package_roots() -> dict[str, Path]:
    """Each package's folder: control/, sim/, app/ of a clone, or site-packages/blindgrasp/... of
    an install (found without importing them: this runs while blindgrasp itself is imported)."""
    return {
        name: Path(importlib.util.find_spec(f"blindgrasp.{name}").submodule_search_locations[0]).resolve()
        for name in PACKAGES
    }


KEEP = 3  # older cache folders kept (switching branches back and forth)


_IMPORT = re.compile(
    r"^(?:from|import)\s+blindgrasp\.((?:control|sim|app)(?:\.\w+)+)", re.MULTILINE
)  # module level only


def compiled_sources(roots: dict[str, Path] | None = None) -> list[Path]:
    """The modules that hold compiled functions and every project module they import at module
    level, directly or not: what the machine code can depend on (globals are frozen into it; a
    compiled function cannot call into a module imported inside a function)."""
    roots = package_roots() if roots is None else roots
    files = {p for root in roots.values() for p in root.rglob("*.py")}
    todo = [p for p in files if re.search(r"^@(?:njit|numba\.)", p.read_text(encoding="utf-8"), re.MULTILINE)]
    seen = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for module in _IMPORT.findall(path.read_text(encoding="utf-8")):
            package, _, rest = module.partition(".")
            stem = roots[package] / rest.replace(".", "/")
            for dep in (stem.with_suffix(".py"), stem / "__init__.py"):
                if dep in files:
                    todo.append(dep)
    return sorted(seen)


def sources_hash(roots: dict[str, Path] | None = None) -> str:
    roots = package_roots() if roots is None else roots
    digest = hashlib.sha256()
    for path in compiled_sources(roots):
        package = next(name for name, root in roots.items() if path.is_relative_to(root))
        digest.update(f"{package}/{path.relative_to(roots[package])}".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_folder() -> Path:
    """<cache>/blindgrasp/numba/<hash of the sources> (NUMBA_CACHE_DIR, when set, replaces <cache>/blindgrasp/numba)."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    base = (
        Path(base) if base else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "blindgrasp" / "numba"
    )
    return base / sources_hash()


@functools.cache
def _named_roots() -> dict[str, Path]:
    return package_roots()


def _roots() -> tuple[Path, ...]:
    return tuple(_named_roots().values())


@functools.cache
def _prepared_folder() -> str | None:
    """The cache folder, made (and the oldest beyond KEEP removed); None if it cannot be written."""
    folder = cache_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        old = sorted(
            (p for p in folder.parent.iterdir() if p.is_dir() and p != folder), key=lambda p: p.stat().st_mtime
        )
        for stale in old[:-KEEP] if len(old) > KEEP else []:
            shutil.rmtree(stale, ignore_errors=True)
        os.utime(folder)
    except OSError:
        return None  # no writable cache: numba compiles every time, slower but right
    return str(folder)


class SourceKeyedLocator(UserProvidedCacheLocator):
    """numba's user-provided-folder locator, for this project's files only, in cache_folder(), under
    each file's place in its package (sim/backends, ...) rather than its absolute path: a clone and
    an installed copy of the same sources share one cache (the folder is keyed to their content)."""

    def __init__(self, py_func, py_file) -> None:
        super().__init__(py_func, py_file)
        folder = Path(py_file).resolve().parent
        roots = _named_roots()
        package = next(name for name, root in roots.items() if folder.is_relative_to(root))
        place = Path(package, folder.relative_to(roots[package]))
        self._cache_path = os.path.join(_prepared_folder(), *place.parts)

    @classmethod
    def from_function(cls, py_func, py_file):
        if not any(Path(py_file).resolve().is_relative_to(r) for r in _roots()) or _prepared_folder() is None:
            return None  # not ours (numba's own locators take it), or nowhere to write
        return super(UserProvidedCacheLocator, cls).from_function(py_func, py_file)


def use_source_keyed_cache() -> None:
    """Put SourceKeyedLocator first among numba's cache locators (once): it serves only this
    project's compiled functions, so numba's configuration, the environment and every other
    library's cache are left as they were. Called by control/__init__.py before any compiled
    function is defined (numba picks a function's locator when it is decorated)."""
    if SourceKeyedLocator not in CacheImpl._locator_classes:
        CacheImpl._locator_classes.insert(0, SourceKeyedLocator)
