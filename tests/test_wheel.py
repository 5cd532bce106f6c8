"""The wheel is a whole package: built from a copy of the source, unpacked away from the source
tree and imported from there alone, it finds the bundled arm inside itself and loads it, for
the default config and for a published run's config that names ``assets/arm9.xml``.

The build runs offline (``pip wheel --no-deps --no-build-isolation``) with the setuptools of
the test extra; a few seconds.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import sys
import tomllib
import zipfile
from pathlib import Path

import bounds
import pytest

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED_POLICY = (ROOT / "experiments" / "results" / "policies"
                    / "cpu_onestep_seed0_2026-12-14.msgpack")


def _source_packages() -> set[str]:
    """Every package of the source tree (a folder with ``__init__.py`` under bgcb_jax/)."""
    return {".".join(p.relative_to(ROOT).parent.parts)
            for p in (ROOT / "bgcb_jax").rglob("__init__.py")}


def _setuptools_builds_wheels() -> bool:
    try:
        version = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return False
    return tuple(int(x) for x in version.split(".")[:2]) >= (70, 1)


def test_pyproject_lists_every_package_and_maps_the_assets():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert set(conf["packages"]) == _source_packages() | {"bgcb_jax.assets"}
    assert conf["package-dir"] == {"bgcb_jax.assets": "assets"}
    assert (ROOT / "assets" / "__init__.py").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    if not _setuptools_builds_wheels():
        pytest.skip("needs setuptools >= 70.1 (the test extra) to build the wheel offline")
    src = tmp_path_factory.mktemp("src")  # a clean copy: no stale build/ from earlier builds
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for folder in ("bgcb_jax", "assets"):
        shutil.copytree(ROOT / folder, src / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    out = tmp_path_factory.mktemp("wheel")
    done = bounds.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(src)], 300)
    assert done.returncode == 0, done.stdout + done.stderr
    (whl,) = out.glob("bgcb_jax-*.whl")
    return whl


def test_wheel_holds_every_module_and_the_arm(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    sources = {p.relative_to(ROOT).as_posix() for p in (ROOT / "bgcb_jax").rglob("*.py")}
    assert sources <= names, sorted(sources - names)
    assert "bgcb_jax/assets/arm9.xml" in names
    assert "bgcb_jax/assets/__init__.py" in names
    assert not any(n.startswith(("tests/", "experiments/", "assets/")) for n in names)


_PROBE = """
import json, sys
import bgcb_jax
from bgcb_jax import config
from bgcb_jax.env.arm import check_arm
from bgcb_jax.training import policy_file

published = config.from_dict(policy_file.load_policy(sys.argv[1])[1]["config"])
model = check_arm(config.EnvConfig()).model
model_old = check_arm(published.env).model
print(json.dumps({
    "package": bgcb_jax.__file__,
    "default": str(config.resolve_model_path(config.DEFAULT_MODEL)),
    "published": published.env.model_path,
    "muscles": [model.nu, model_old.nu],
    "joints": model.njnt,
}))
"""


def test_unpacked_wheel_loads_the_arm_from_another_directory(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    done = bounds.run([sys.executable, "-c", _PROBE, str(PUBLISHED_POLICY)], 300, cwd=cwd,
                      env=env)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert Path(got["package"]).parent == site / "bgcb_jax"
    arm = site / "bgcb_jax" / "assets" / "arm9.xml"
    assert Path(got["default"]) == arm
    assert arm.read_bytes() == (ROOT / "assets" / "arm9.xml").read_bytes()
    assert got["published"] == "assets/arm9.xml"
    assert got["muscles"] == [9, 9] and got["joints"] == 2
