"""MkDocs hook (mkdocs.yml, ``hooks:``): every qdlib module has its API page.

Each subpackage ``qdlib/<name>/`` is documented by ``docs/api/<name>.md`` and the top-level
modules by ``docs/api/toplevel.md``, one ``::: qdlib.<name>.<module>`` block per module. A
module without its block is a warning, so ``mkdocs build --strict`` (``make lint``) fails
until the page lists it; a block naming a module that is gone fails in mkdocstrings itself.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any

log = logging.getLogger("mkdocs.hooks.qdlib_api")


def _documented(page: Path) -> set[str]:
    if not page.is_file():
        return set()
    return set(re.findall(r"^:::\s+(\S+)", page.read_text(), flags=re.MULTILINE))


def on_pre_build(config: Any, **kwargs: Any) -> None:
    root = Path(config["config_file_path"]).parent
    package = root / "qdlib"
    api = Path(config["docs_dir"]) / "api"
    expected: dict[Path, list[str]] = {api / "toplevel.md": []}
    for path in sorted(package.glob("*.py")):
        if path.name != "__init__.py":
            expected[api / "toplevel.md"].append(f"qdlib.{path.stem}")
    for sub in sorted(p for p in package.iterdir() if (p / "__init__.py").is_file()):
        names = [f"qdlib.{sub.name}.{p.stem}" for p in sorted(sub.glob("*.py"))]
        expected[api / f"{sub.name}.md"] = [n for n in names if not n.endswith(".__init__")]
    for page, modules in expected.items():
        missing = sorted(set(modules) - _documented(page))
        if missing:
            log.warning(
                "%s lacks the API block of %s: add '::: <module>' for each (docs/api/*.md)",
                page.relative_to(root),
                ", ".join(missing),
            )
