"""The wheel ships every subpackage and the configs."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "fgposer").rglob("__init__.py")
    }
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages"


def test_every_config_file_is_shipped():
    """The installed package (or the checkout) finds every file of configs/."""
    from fgposer.config import config_path

    files = sorted((ROOT / "configs").rglob("*.toml"))
    assert len(files) > 10
    for path in files:
        relative = path.relative_to(ROOT / "configs").as_posix()
        assert config_path(relative).read_bytes() == path.read_bytes(), relative
