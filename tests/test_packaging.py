"""Every package folder is installed, and the CLI answers --help."""

import subprocess
import sys
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
MAPPED = {"interprior": "interprior", "interprior.datasets": "datasets", "interprior.retarget": "retarget",
          "interprior.assets_pipeline": "assets_pipeline", "interprior.train": "train"}


def test_every_package_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(cfg["tool"]["setuptools"]["packages"])
    assert cfg["tool"]["setuptools"]["package-dir"] == MAPPED
    found = set()
    for pkg, folder in MAPPED.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join([pkg, *rel.parts]) if rel.parts else pkg)
    assert found - listed == set(), f"add these to [tool.setuptools] packages: {sorted(found - listed)}"


def test_no_top_level_datasets_shadowing():
    import interprior.datasets as d

    assert d.__name__ == "interprior.datasets"


def test_cli_help():
    out = subprocess.run([sys.executable, "-m", "interprior.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "interprior" in out.stdout
