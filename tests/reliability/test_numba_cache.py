"""The kernels compile and cache in a read-only install with a read-only home.

A copy of the package is bind-mounted read-only, and so is the home folder, as in a container
with a read-only root file system; ``TMPDIR`` stays writable. A control module in the same
tree that uses numba's own ``njit(cache=True)`` fails there with numba's "no locator
available"; the project's kernels (``stylepredict._numba.njit``) compile, cache into a private
folder under ``TMPDIR``, and a second process loads them from it. Needs ``mount`` (root on
Linux); elsewhere the test is skipped with the reason.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import stylepredict
from reliability.test_plausibility_kernel import _deviation_reference

CONTROL = """from numba import njit


@njit(cache=True)
def plus_one(x):
    return x + 1
"""

PROBE = """
import json, sys
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
sys.path.insert(0, {root!r})
import numpy as np
import stylepredict
what = sys.argv[1]
if what == "control":
    try:
        import control_kernel
    except RuntimeError as exc:
        print(json.dumps({{"error": str(exc)}}))
    else:
        print(json.dumps({{"error": None}}))
else:
    import os
    import numba
    numba.config.THREADING_LAYER = "workqueue"  # a setting made in code must survive
    from stylepredict.tracks._plausibility_kernels import deviation
    dev, blame = deviation(
        np.arange(5) * 0.1, np.array([0.0, 0, 5, 0, 0]), np.zeros(5), np.ones(4, bool),
        30.0, 1.0, False, 6.0, 10,
    )
    print(json.dumps({{
        "package": stylepredict.__file__,
        "blame": blame.tolist(),
        "cache_path": deviation.stats.cache_path,
        "hits": sum(deviation.stats.cache_hits.values()),
        "misses": sum(deviation.stats.cache_misses.values()),
        "threading_layer": numba.config.THREADING_LAYER,
        "env": os.environ.get("NUMBA_CACHE_DIR"),
    }}))
"""


def _mount_read_only(source: Path, target: Path) -> None:
    target.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "--bind", str(source), str(target)], check=True, capture_output=True)
    try:
        subprocess.run(
            ["mount", "-o", "remount,ro,bind", str(target)], check=True, capture_output=True
        )
    except subprocess.CalledProcessError:
        subprocess.run(["umount", str(target)], check=False)
        raise


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[dict[str, Path]]:
    if sys.platform != "linux" or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root and mount(8) to make read-only bind mounts")
    src = tmp_path / "src"
    shutil.copytree(
        Path(stylepredict.__file__).parent,
        src / "stylepredict",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    (src / "control_kernel.py").write_text(CONTROL)
    home = tmp_path / "home"
    home.mkdir()
    mounted: list[Path] = []
    try:
        for source, target in ((src, tmp_path / "ro-src"), (home, tmp_path / "ro-home")):
            try:
                _mount_read_only(source, target)
            except (subprocess.CalledProcessError, OSError) as exc:
                pytest.skip(f"cannot make a read-only bind mount here: {exc}")
            mounted.append(target)
        tmpdir = tmp_path / "tmp"
        tmpdir.mkdir()
        yield {"root": tmp_path / "ro-src", "home": tmp_path / "ro-home", "tmp": tmpdir}
    finally:
        for target in reversed(mounted):
            subprocess.run(["umount", str(target)], check=False)


def _probe(paths: dict[str, Path], what: str) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(paths["home"]), TMPDIR=str(paths["tmp"]))
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(root=str(paths["root"])), what],
        capture_output=True,
        text=True,
        cwd=paths["home"],
        env=env,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_kernels_cache_in_a_read_only_install(read_only: dict[str, Path]) -> None:
    # the control: numba's own njit(cache=True) cannot cache here
    control = _probe(read_only, "control")
    assert "no locator available" in str(control["error"])

    first = _probe(read_only, "kernel")
    assert str(first["package"]).startswith(str(read_only["root"]))
    x = np.array([0.0, 0, 5, 0, 0])  # the probe's track: the kernel's answer is the reference's
    blame = _deviation_reference(
        np.arange(5) * 0.1, [x, np.zeros(5)], np.ones(4, bool), 30.0, 1.0, False, 6.0
    )[1]
    assert first["blame"] == blame.tolist()
    folder = read_only["tmp"] / f"stylepredict-numba-{os.getuid()}"
    assert str(first["cache_path"]).startswith(str(folder))
    assert first["misses"] == 1 and first["hits"] == 0  # compiled, then written to the cache
    mode = folder.stat().st_mode
    assert not mode & (stat.S_IWGRP | stat.S_IWOTH)

    # numba's settings made in code stay, and the environment is not touched
    assert first["threading_layer"] == "workqueue" and first["env"] is None

    second = _probe(read_only, "kernel")
    assert second["hits"] == 1 and second["misses"] == 0  # loaded from the private cache


@pytest.mark.parametrize("kind", ["world-writable", "another owner", "a link"])
def test_a_folder_another_user_could_write_to_is_not_used(
    read_only: dict[str, Path], kind: str
) -> None:
    """numba's cache files are pickles: a folder of that name that another user could write
    to is refused, with one line that says what to set, and nothing is written into it."""
    folder = read_only["tmp"] / f"stylepredict-numba-{os.getuid()}"
    target = read_only["tmp"] / "elsewhere"
    target.mkdir(mode=0o700)
    if kind == "world-writable":
        folder.mkdir()
        folder.chmod(0o777)
        target = folder
    elif kind == "another owner":
        folder.mkdir(mode=0o700)
        os.chown(folder, 65534, 65534)
        target = folder
    else:
        folder.symlink_to(target)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(read_only["home"]), TMPDIR=str(read_only["tmp"]))
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(root=str(read_only["root"])), "kernel"],
        capture_output=True,
        text=True,
        cwd=read_only["home"],
        env=env,
        timeout=300,
    )
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: numba cannot cache the kernels of "), last
    assert "is refused" in last and "set NUMBA_CACHE_DIR" in last, last
    assert not any(target.iterdir())
