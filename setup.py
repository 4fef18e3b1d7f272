"""Build hook: a wheel carries the shipped model and the demo recording as package data.

``model/`` and ``recordings/`` sit beside the package in the checkout, where setuptools'
package data cannot reach them, so ``build_py`` copies the files that
``catviz/core/assets.py`` names (:data:`WHEEL_FILES`, :data:`OPTIONAL_WHEEL_FILES`) into
``catviz/_shipped/`` of the build. An editable install reads the checkout's own folders
and copies nothing. Everything else is declared in pyproject.toml.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


def _assets():
    """catviz/core/assets.py by its path: importing the catviz package would need its
    dependencies, which a build environment does not have."""
    spec = importlib.util.spec_from_file_location(
        "_catviz_assets", HERE / "catviz" / "core" / "assets.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BuildPyWithShippedFiles(build_py):
    """``build_py`` plus the shipped files under ``catviz/_shipped/``."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        assets = _assets()
        missing = [str(rel) for rel in assets.WHEEL_FILES if not (HERE / rel).is_file()]
        if missing:
            raise SystemExit(
                f"cannot build a wheel without {', '.join(missing)} "
                "(see catviz/core/assets.py WHEEL_FILES)"
            )
        optional = [rel for rel in assets.OPTIONAL_WHEEL_FILES if (HERE / rel).is_file()]
        target = Path(self.build_lib) / "catviz" / assets.SHIPPED_DIR_NAME
        for rel in (*assets.WHEEL_FILES, *optional):
            self.mkpath(str((target / rel).parent))
            self.copy_file(str(HERE / rel), str(target / rel))


setup(cmdclass={"build_py": BuildPyWithShippedFiles})
