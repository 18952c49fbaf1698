"""An installed wheel carries the shipped configs, regressors and rigs: `init-config` writes
a pipeline config in another folder and a run from it works without the source tree."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from mocap_pipeline.files import sha256_file

REPO = Path(__file__).resolve().parents[1]
#: what a wheel is built from (a copy: no stale build/ folder of the tree leaks in)
SOURCES = ("mocap_pipeline", "uplift", "regressors", "pipelines", "pyproject.toml",
           "README.md")


@pytest.fixture(scope="module")
def wheel_site(tmp_path_factory) -> Path:
    """The wheel built from a copy of the sources, unpacked as an install would lay it."""
    root = tmp_path_factory.mktemp("wheel")
    src = root / "src"
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(path, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(root / "dist")], check=True)
    (wheel,) = (root / "dist").glob("mocap_pipeline-*.whl")
    with zipfile.ZipFile(wheel) as z:  # the package data travels inside it
        names = set(z.namelist())
    assert "mocap_pipeline/pipeline_data/amass_h36m.yaml" in names
    assert "mocap_pipeline/regressor_data/h36m17_smpl.yaml" in names
    site = root / "site"  # pip installs it there, console script included (deps: ours)
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                    "--target", str(site), str(wheel)], check=True)
    return site


def _cli(site: Path, cwd: Path, *args: str, env: dict | None = None):
    """The installed ``mocap-pipeline`` console script, the install first on the path."""
    environ = {**os.environ, "PYTHONPATH": str(site), **(env or {})}
    return subprocess.run([sys.executable, str(site / "bin" / "mocap-pipeline"), *args],
                          cwd=cwd, env=environ, capture_output=True, text=True)


def test_the_installed_package_is_the_one_imported(wheel_site, tmp_path):
    found = subprocess.run([sys.executable, "-c", "import mocap_pipeline; "
                            "print(mocap_pipeline.__file__)"], cwd=tmp_path, text=True,
                           env={**os.environ, "PYTHONPATH": str(wheel_site)},
                           capture_output=True, check=True).stdout.strip()
    assert Path(found).is_relative_to(wheel_site), found


@pytest.mark.slow
def test_a_run_from_the_wheel_with_a_config_it_wrote(wheel_site, tmp_path, model_dir,
                                                     demo_archive):
    work = tmp_path / "elsewhere"
    work.mkdir()
    made = _cli(wheel_site, work, "init-config", "amass_h36m", "--output", "my.yaml")
    assert made.returncode == 0, made.stderr
    text = (work / "my.yaml").read_text()
    assert "regressor: ${H36M_REGRESSOR}" in text and "init-config amass_h36m" in text
    again = _cli(wheel_site, work, "init-config", "amass_h36m", "--output", "my.yaml")
    assert again.returncode == 2 and "already exists" in again.stderr

    archive = work / "amass" / "CMU" / "01"
    archive.mkdir(parents=True)
    shutil.copy(demo_archive / "CMU" / "01" / "01_01_poses.npz", archive)
    env = {"AMASS_ROOT": str(work / "amass"), "BODY_MODELS": str(model_dir),
           "CORPUS_OUT": str(work / "corpus"), "H36M_REGRESSOR": "h36m17"}
    ran = _cli(wheel_site, work, "run", "my.yaml", "--no-progress", env=env)
    assert ran.returncode == 0, ran.stderr
    manifest = json.loads((work / "corpus" / "manifest.json").read_text())
    assert manifest["totals"]["clips"] > 0
    assert manifest["config"]["splits"] == "uplift_paper"
    entries = {m["file"]: m for m in manifest["regressor"]["models"]}
    smplh = entries["shipped:h36m17_synthetic_smpl.npz"]  # the wheel's copy, by its hash
    shipped = wheel_site / "mocap_pipeline" / "regressor_data"
    assert smplh["sha256"] == sha256_file(shipped / "h36m17_synthetic_smpl.npz")
    assert smplh["sidecar_sha256"] == sha256_file(shipped / "h36m17_synthetic_smpl.yaml")
