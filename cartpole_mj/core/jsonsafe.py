"""Strict JSON output: never an ``Infinity`` or ``NaN`` literal (issue 21 item 3).

:func:`dumps` replaces every non-finite number (Python or numpy, at any depth) by ``null`` and lists
why under the top-level key ``"null_reasons"`` (``{"held_out.rms_theta": "not finite: inf"}``), then
serialises with ``json.dumps(..., allow_nan=False)``, so a non-finite value that slipped past the
sanitiser raises instead of printing invalid JSON.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

__all__ = ["NULL_REASONS", "dumps", "sanitise"]

NULL_REASONS = "null_reasons"
"""Top-level key of the reasons for each ``null`` the sanitiser wrote (JSON path -> reason)."""


def sanitise(obj: Any, reasons: dict[str, str] | None = None, path: str = "") -> Any:
    """``obj`` with numpy types made plain and non-finite floats replaced by None (reasons by path)."""
    if reasons is None:
        reasons = {}
    if isinstance(obj, dict):
        return {k: sanitise(v, reasons, f"{path}.{k}" if path else str(k)) for k, v in obj.items()}
    # numpy only if it is loaded: without it no numpy value can exist, and importing this module
    # (every command-line module does) must not cost numpy's import (issue 25: start < 0.5 s)
    np = sys.modules.get("numpy")
    if isinstance(obj, (list, tuple)) or (np is not None and isinstance(obj, np.ndarray)):
        return [sanitise(v, reasons, f"{path}[{i}]") for i, v in enumerate(obj)]
    if np is not None and isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        reasons[path or "."] = f"not finite: {obj!r}"
        return None
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """``obj`` as strict JSON (module docstring); ``kwargs`` go to :func:`json.dumps`."""
    reasons: dict[str, str] = {}
    clean = sanitise(obj, reasons)
    if reasons:
        if isinstance(clean, dict):
            clean[NULL_REASONS] = reasons
        else:
            clean = {"value": clean, NULL_REASONS: reasons}
    return json.dumps(clean, allow_nan=False, **kwargs)
