"""What ``run`` and ``rig`` print about the scheme: only what the run's mode uses."""

from __future__ import annotations

from typing import Any

__all__ = ["scheme_header", "switch_text", "uses_target_energy"]


def scheme_header(config: Any, stabilizer: str) -> str:
    """``scheme=... [mode=...] [swingup=... [Ebar*=...]] [stabilizer=...]`` for ``config.mode``.

    ``full``: the swing-up law and the stabiliser (the selector switches between them);
    ``stabilizer``: the stabiliser only; ``swingup``: the swing-up law only. ``stabilizer`` is the name
    of the law in use (``scheme.stabilizer.name``), never a placeholder.
    """
    mode = config.mode
    parts = [f"scheme={config.scheme}"]
    if mode != "full":
        parts.append(f"mode={mode}")
    if mode != "stabilizer":
        parts.append(f"swingup={config.swingup_law}")
    if mode != "swingup":
        parts.append(f"stabilizer={stabilizer}")
    return " ".join(parts)


def uses_target_energy(config: Any) -> bool:
    """The thesis swing-up law runs, so its target energy ``Ebar*`` matters."""
    return config.mode != "stabilizer" and config.swingup_law == "thesis"


def switch_text(config: Any, metrics: dict) -> str:
    """``switch to stabiliser: ...   `` in full mode (the selector runs), else nothing."""
    if config.mode != "full":
        return ""
    st = metrics["switch_time"]
    return f"switch to stabiliser: {'never' if st is None else f'{st:.3f} s'}   "
