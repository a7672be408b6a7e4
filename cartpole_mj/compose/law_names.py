"""The names and help lines of the built-in swing-up laws, without the laws (a light module).

The command line lists the laws in ``--swingup``'s choices and help when it builds its parser; it must
not import the registry for that (:mod:`cartpole_mj.compose.registry` designs LQR gains with
python-control and scipy.signal: a second of start-up for ``cartpole-mj view --help``). The registry
registers each built-in law with its line from :data:`BUILTIN_SWINGUP_LAWS` (one definition), and
:func:`swingup_law_help` adds the laws registered at run time once the registry is loaded.
"""

from __future__ import annotations

import sys

__all__ = ["BUILTIN_SWINGUP_LAWS", "DEFAULT_SWINGUP_LAW", "swingup_law_help"]

DEFAULT_SWINGUP_LAW = "thesis"
"""The thesis law of the scheme, with the thesis selector (unchanged numbers)."""

BUILTIN_SWINGUP_LAWS: dict[str, str] = {
    "thesis": "the scheme's thesis law, (4.12)+(4.15) explicit / (6.15)+(6.18) implicit, thesis "
              "selector (default)",
    "energy-pumping": "saturated energy pumping (Astrom & Furuta 2000) with a bounded cart term, a "
                      "track guard and an adaptive target energy, gains from the limits and track (on "
                      "the plant: its motor and delays), explicit or implicit coordinates (--scheme); "
                      "basin selector",
    "optimal": "iLQR plan on the plant's own MuJoCo model (mjd_transitionFD), tracked by TVLQR; "
               "the reference for how fast is possible; seconds to design (from the shipped "
               "plan family), then cached on disk "
               "($CARTPOLE_MJ_CACHE, default ~/.cache/cartpole-mj); basin selector",
}
"""Help line of each built-in swing-up law, in registration order (``thesis`` first); the registry
(:mod:`~cartpole_mj.compose.registry`, ``thesis``, ``energy-pumping``) and :mod:`~cartpole_mj.compose.laws`
(``optimal``) register them with these lines."""

_REGISTRY = "cartpole_mj.compose.registry"


def swingup_law_help() -> dict[str, str]:
    """Help line of every swing-up law by name, ``thesis`` first: the built-in ones, and once the
    registry is loaded (a library user registered a law) every registered one, as the registry has
    them. Never imports the registry itself."""
    names = dict(BUILTIN_SWINGUP_LAWS)
    registry = sys.modules.get(_REGISTRY)
    if registry is not None:
        names.update(registry.SWINGUP_LAW_HELP)
    return names
