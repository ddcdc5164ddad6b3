"""Packaging: one import namespace, no tests installed, no generic top-level names taken.

The wheel is built from this checkout; installed (without its dependencies, which the test
environment has) into a folder of its own beside another distribution that owns the
top-level name ``baselines``, both import, from a working directory whose own ``worlds/``,
``envs/`` and ``experiments/`` folders would have shadowed the project's packages before.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # a copy of the sources without build output: setuptools would reuse a stale build/
    src = tmp_path_factory.mktemp("src") / "shoslif-sim"
    anywhere = shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache",
        ".hypothesis",
    )  # fmt: skip

    def ignore(folder, names):
        at_root = {"results", "data", "models", ".cache"} if Path(folder) == ROOT else set()
        return set(anywhere(folder, names)) | (at_root & set(names))

    shutil.copytree(ROOT, src, ignore=ignore)
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(src)],
        check=True, capture_output=True, timeout=600,
    )  # fmt: skip
    (whl,) = out.glob("shoslif_sim-*.whl")
    return whl


PACKAGE_DIRS = {"shoslif_sim": "shoslif_sim", "worlds": "shoslif_sim/worlds",
                "envs": "shoslif_sim/envs", "baselines": "shoslif_sim/baselines",
                "experiments": "shoslif_sim/experiments"}  # fmt: skip


def test_the_wheel_installs_one_namespace_and_no_tests(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"shoslif_sim"}
    # every package of the repository's folders is in the wheel, under the namespace
    for folder, dest in PACKAGE_DIRS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            member = f"{dest}/{init.relative_to(ROOT / folder).as_posix()}"
            assert member in names, f"{init.relative_to(ROOT)} is not installed as {member}"
    for member in (
        "shoslif_sim/vocabulary.py",
        "shoslif_sim/worlds/data/eb3_loop.yaml",
        "shoslif_sim/envs/backends/assets/labmate.urdf",
        "shoslif_sim/baselines/agents.py",
        "shoslif_sim/experiments/cli.py",
    ):
        assert member in names
    assert not [n for n in names if "/tests/" in n or n.startswith("tests/")]
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry).decode()
    assert "shoslif-sim = shoslif_sim.experiments.cli:main" in text
    assert "[shoslif_sim.agents]" in text and "shoslif-state" in text


def test_it_imports_beside_another_baselines_and_a_users_folders(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
         str(wheel)],
        check=True, capture_output=True, timeout=600,
    )  # fmt: skip
    other = tmp_path / "other" / "baselines"  # someone else's distribution of that name
    other.mkdir(parents=True)
    (other / "__init__.py").write_text("OWNER = 'another distribution'\n")
    user = tmp_path / "user"  # a user's script folder with folders of generic names
    for name in ("worlds", "envs", "experiments"):
        (user / name).mkdir(parents=True)
        (user / name / "__init__.py").write_text("raise ImportError('the user folder')\n")
    code = (
        "import sys; sys.path.remove('') if '' in sys.path else None\n"
        # the test environment's editable install must not supply what the wheel lacks
        "sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f)]\n"
        f"sys.path[:0] = [{str(user)!r}, {str(site)!r}, {str(other.parent)!r}]\n"
        "import baselines\n"
        "assert baselines.OWNER == 'another distribution', baselines.__file__\n"
        "import shoslif_sim.envs, shoslif_sim.worlds, shoslif_sim.baselines\n"
        "from shoslif_sim import RPTRegressor\n"
        "from shoslif_sim.baselines import ALVINNAgent\n"
        "import shoslif_sim.experiments.cli, shoslif_sim.experiments.chapters\n"
        "import shoslif_sim.experiments.benchmarks\n"
        "assert len(shoslif_sim.experiments.chapters.artefact_names()) > 20\n"
        "for m in (shoslif_sim.envs, shoslif_sim.worlds, shoslif_sim.baselines):\n"
        f"    assert m.__file__.startswith({str(site)!r}), m.__file__\n"
        "print('ok', shoslif_sim.worlds.load_layout('eb2_corner').length_m > 10)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=user, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().endswith("ok True")
