"""Lazy imports of optional dependencies with an error that names the extra to install."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["import_optional"]


def import_optional(module: str, extra: str) -> ModuleType:
    """Import ``module`` or raise ``ImportError`` telling which extra provides it.

    >>> import_optional("math", "render").sqrt(4.0)
    2.0
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        raise ImportError(
            f"{top!r} is needed for this feature but is not installed; "
            f"install it with: pip install 'uavugv-env[{extra}]'"
        ) from exc
