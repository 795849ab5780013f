"""The explorer's page: ``page.html`` with ``explorer.js`` inlined, served or exported whole.

Served (``page()``), the script asks the API of :mod:`multinav.explorer.server`; exported
(``page(data)``), ``data`` is built in as JSON and the page plays its episodes with no server:
no editing, the same drawing.
"""

from __future__ import annotations

import json
from importlib.resources import files


def _asset(name: str) -> str:
    return files("multinav.explorer").joinpath(name).read_text(encoding="utf-8")


def page(data: dict | None = None) -> str:
    """The page's HTML; with ``data`` (:func:`multinav.explorer.export.static_data`), self-contained."""
    embedded = "null" if data is None else json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    script = _asset("explorer.js")
    return _asset("page.html").replace("/*DATA*/null", embedded).replace("/*SCRIPT*/", script)
