"""Selector parameters of a query, as a dict."""

from __future__ import annotations

from typing import Any

from roomsense.agents.session import parse_selector_params


def query_params(query: Any) -> dict[str, str]:
    """Zenoh's ``;``-separated parameters; ``&``-separated ones (as in URLs) are accepted too."""
    params: dict[str, str] = {}
    for name, value in parse_selector_params(query).items():
        if "&" in value:
            first, *rest = value.split("&")
            params[name] = first
            for pair in rest:
                extra, _, extra_value = pair.partition("=")
                if extra:
                    params[extra] = extra_value
        else:
            params[name] = value
    return params
