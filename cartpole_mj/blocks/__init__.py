"""Layer 3, blocks of the diagram around the laws: selector, integrator, scheme, safety envelope.

:mod:`.selector` (hysteresis gates (4.41) and the basin selector), :mod:`.integrator` (the velocity
command ``v_bar`` with its limits), :mod:`.scheme` (``ControlScheme``: the only state of the diagram),
:mod:`.stacking` (B schemes as one on ``(B,)`` arrays), :mod:`.safety` (the rig's safety envelope).
Pure: no MuJoCo, no I/O. Imports :mod:`cartpole_mj.controllers`, :mod:`cartpole_mj.core` and
:mod:`cartpole_mj.schema` only.
"""
