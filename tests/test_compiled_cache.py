"""The compiled kernels' cache key: every module the machine code can depend on, and no other."""

import shutil

from control.compiled import PACKAGES, ROOT, compiled_sources, sources_hash


def test_the_cache_key_follows_what_compiled_code_depends_on(tmp_path):
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    names = {str(p.relative_to(tmp_path)) for p in compiled_sources(tmp_path)}
    assert {"sim/mujoco_kernels.py", "sim/paper_kernels.py", "control/kinematics.py", "sim/push.py"} <= names
    assert "control/gains.py" in names  # imported by a compiled module: its constants can be frozen in
    assert not {"app/cli.py", "sim/run.py", "sim/sweep.py", "app/server.py"} & names
    before = sources_hash(tmp_path)
    cli = tmp_path / "app" / "cli.py"
    cli.write_text(cli.read_text() + "\n# an edit of the command line\n")
    assert sources_hash(tmp_path) == before  # no recompilation for it
    gains = tmp_path / "control" / "gains.py"
    gains.write_text(gains.read_text() + "\n# an edit of a module compiled code imports\n")
    assert sources_hash(tmp_path) != before
