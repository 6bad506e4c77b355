"""Where numba keeps the compiled kernels: a folder named after a hash of the project's sources.

numba's own cache (`cache=True`, beside each module) is invalidated only when the function's own
file changes, not when a compiled function it calls changes in another file: after such an
edit (a `git pull`, say) the old machine code would run. Keying the whole cache to the sources
makes a change of any module the compiled code can depend on start from a fresh cache (an edit
of the command line or the web app does not). Imported first by every package.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("control", "sim", "app")
KEEP = 3  # older cache folders kept (switching branches back and forth)


_IMPORT = re.compile(r"^(?:from|import)\s+((?:control|sim|app)\.\w+)", re.MULTILINE)  # module level only


def compiled_sources(root: Path = ROOT) -> list[Path]:
    """The modules that hold compiled functions and every project module they import at module
    level, directly or not: what the machine code can depend on (globals are frozen into it; a
    compiled function cannot call into a module imported inside a function)."""
    files = {p for package in PACKAGES for p in (root / package).glob("*.py")}
    todo = [p for p in files if re.search(r"^@(?:njit|numba\.)", p.read_text(encoding="utf-8"), re.MULTILINE)]
    seen = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for module in _IMPORT.findall(path.read_text(encoding="utf-8")):
            dep = root / (module.replace(".", "/") + ".py")
            if dep in files:
                todo.append(dep)
    return sorted(seen)


def sources_hash(root: Path = ROOT) -> str:
    digest = hashlib.sha256()
    for path in compiled_sources(root):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def use_source_keyed_cache() -> None:
    """Point numba at <cache>/blindgrasp/numba/<hash of the sources>, unless NUMBA_CACHE_DIR is set."""
    import numba

    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "blindgrasp" / "numba"
    folder = base / sources_hash()
    if numba.config.CACHE_DIR == str(folder):
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        old = sorted((p for p in base.iterdir() if p.is_dir() and p != folder), key=lambda p: p.stat().st_mtime)
        for stale in old[:-KEEP] if len(old) > KEEP else []:
            shutil.rmtree(stale, ignore_errors=True)
        os.utime(folder)
    except OSError:
        return  # no writable cache: numba compiles every time, slower but right
    os.environ["NUMBA_CACHE_DIR"] = str(folder)  # worker processes inherit it
    numba.config.CACHE_DIR = str(folder)
