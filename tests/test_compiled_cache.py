"""The compiled kernels' cache key: every module the machine code can depend on, and no other."""

import shutil

from blindgrasp.compiled import compiled_sources, package_roots, sources_hash


def test_the_cache_key_follows_what_compiled_code_depends_on(tmp_path):
    roots = {}
    for package, root in package_roots().items():
        roots[package] = tmp_path / package
        shutil.copytree(root, roots[package], ignore=shutil.ignore_patterns("__pycache__"))
    names = {str(p.relative_to(tmp_path)) for p in compiled_sources(roots)}
    assert {
        "sim/backends/mujoco_kernels.py",
        "sim/backends/paper_kernels.py",
        "control/kinematics.py",
        "sim/backends/push.py",
        "sim/backends/snapshot.py",
    } <= names
    assert "control/gains.py" in names  # imported by a compiled module: its constants can be frozen in
    assert not {"app/cli/main.py", "sim/run.py", "sim/study/sweep.py", "app/web/server.py"} & names
    before = sources_hash(roots)
    cli = tmp_path / "app" / "cli" / "main.py"
    cli.write_text(cli.read_text() + "\n# an edit of the command line\n")
    assert sources_hash(roots) == before  # no recompilation for it
    gains = tmp_path / "control" / "gains.py"
    gains.write_text(gains.read_text() + "\n# an edit of a module compiled code imports\n")
    assert sources_hash(roots) != before
