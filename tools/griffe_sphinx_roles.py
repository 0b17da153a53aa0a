"""Griffe extension for the documentation site (mkdocs.yml): Sphinx roles as code spans.

qdlib's docstrings name other objects the Sphinx way, ``:func:`table_vs_pitch``` or
``:mod:`~qdlib.tables.sweeps```; mkdocstrings renders Markdown, where the role would show as
text. This rewrites each role to a plain code span (``~`` keeping the last name, as Sphinx
does) when griffe loads the docstring; the source files are not touched.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:mod|func|class|meth|attr|data|obj|exc|const):`(~?)([^`]+)`")


def _code_span(match: re.Match[str]) -> str:
    tilde, target = match.groups()
    return f"`{target.rsplit('.', 1)[-1] if tilde else target}`"


class SphinxRoles(griffe.Extension):
    """Rewrite Sphinx cross-reference roles in every docstring to Markdown code spans."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _ROLE.sub(_code_span, obj.docstring.value)
