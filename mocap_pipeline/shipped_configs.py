"""The pipeline configs shipped with the package (the repository's ``pipelines/``), and
``init-config``: a copy of one to edit, from a source tree or an installed wheel."""

from __future__ import annotations

from pathlib import Path

from .errors import ConfigError
from .files import write_bytes


def _pipelines_dir() -> Path:
    """The source tree's top-level ``pipelines/``, else the wheel's ``pipeline_data``."""
    package = Path(__file__).resolve().parent
    tree = package.parent / "pipelines"
    return tree if tree.is_dir() else package / "pipeline_data"


PIPELINE_DIR = _pipelines_dir()


def shipped_pipelines() -> list[str]:
    """Names of the shipped configs (``amass_h36m``, ``amass_h36m_world``, ``amass_3dhp``,
    ``demo``)."""
    return sorted(p.stem for p in PIPELINE_DIR.glob("*.yaml"))


def init_config(name: str, output: str | Path, overwrite: bool = False) -> Path:
    """Write the shipped config `name` to `output` (a .yaml path) for editing; relative
    paths in it then resolve against `output`'s folder. Refuses to replace a file."""
    source = PIPELINE_DIR / f"{name}.yaml"
    if not source.is_file():
        raise ConfigError(f"no shipped pipeline config {name!r}; shipped: "
                          f"{', '.join(shipped_pipelines())}")
    output = Path(output)
    if output.is_dir():
        output = output / source.name
    if output.exists() and not overwrite:
        raise ConfigError(f"{output}: already exists; choose another --output or pass "
                          "--overwrite")
    header = f"# written by `mocap-pipeline init-config {name}`; edit freely\n"
    write_bytes(output, (header + source.read_text()).encode())
    return output
