"""Stack per-run blocks of the diagram into one block evaluated on ``(B,)`` arrays (the batch engine).

Every block of the diagram (a control law, its gains, the selector, the command limits, a sensor
spec) is a frozen dataclass whose methods work on floats and on numpy arrays (:mod:`cartpole_mj.core._math`).
A batch of ``B`` runs is evaluated by *the same* methods on ``(B,)`` arrays: :func:`stack` turns ``B``
instances of one class into one instance whose differing numeric fields are ``(B,)`` arrays, and
:class:`VectorLaw` evaluates laws of different classes group by group. Nothing here knows a particular
law, selector or plant: adding one needs no edit in the batch engine.
"""

from __future__ import annotations

import copy
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np

from cartpole_mj.core.coords import ExplicitState, coordinate_map_for

__all__ = ["UnstackableError", "VectorLaw", "stack"]


class UnstackableError(TypeError):
    """The objects cannot be merged into one (different classes, or a non-numeric field differs)."""


def stack(objs: list[Any], column: bool = False) -> Any:
    """One object whose numeric fields are ``(B,)`` arrays where ``objs`` differ.

    ``objs`` are validated instances of one frozen dataclass (a control law, its gains, the
    selector); fields equal in all of them stay scalars (so the float fast paths stay exact).
    ``column``: the differing fields are ``(B, 1)`` columns instead, for the block evaluated on
    ``(B, T)`` arrays (row ``i`` run ``i``'s whole run: ``compose.simulate.batch_energies``).
    Raises :class:`UnstackableError` if they cannot be stacked.
    """
    first = objs[0]
    if all(o is first for o in objs):
        return first
    if all(type(o) is type(first) for o in objs):
        try:
            if all(o == first for o in objs[1:]):
                return first
        except ValueError:  # fields that are already arrays
            pass
    if is_dataclass(first) and not isinstance(first, type):
        if any(type(o) is not type(first) for o in objs):
            raise UnstackableError(f"mixed classes {sorted({type(o).__name__ for o in objs})}")
        new = copy.copy(first)
        for f in fields(first):
            object.__setattr__(new, f.name, stack([getattr(o, f.name) for o in objs], column))
        return new
    if all(isinstance(o, int | float) and not isinstance(o, bool) for o in objs):
        out = np.array(objs, dtype=float)
        return out[:, None] if column else out
    if all(isinstance(o, bool | np.bool_) for o in objs):
        out = np.array(objs, dtype=bool)
        return out[:, None] if column else out
    if all(isinstance(o, tuple) for o in objs) and len({len(o) for o in objs}) == 1:
        return tuple(stack(list(col), column) for col in zip(*objs, strict=True))
    raise UnstackableError(f"cannot stack differing values of type {type(first).__name__}")


class VectorLaw:
    """Per-run control laws evaluated on a batch: stacked where possible, else group by group.

    Behaves like one :class:`~cartpole_mj.controllers.base.Controller` on explicit ``(B,)`` states:
    each group gets its own coordinate map (:func:`~cartpole_mj.core.coords.coordinate_map_for`), so the
    scheme that holds a ``VectorLaw`` declares explicit coordinates.

    Parameters
    ----------
    laws : list of Controller
        One law per run.
    l_nominal : sequence of float
        Nominal pendulum length of each run (for the implicit coordinate map).
    """

    coordinates = "explicit"

    def __init__(self, laws: list[Any], l_nominal: Any) -> None:
        l_nominal = np.asarray(l_nominal, dtype=float)
        self.n = len(laws)
        self.name = laws[0].name if all(law.name == laws[0].name for law in laws) else "mixed"
        self.groups: list[tuple[np.ndarray | None, Any, Any]] = []
        classes: dict[type, list[int]] = {}
        for i, law in enumerate(laws):
            classes.setdefault(type(law), []).append(i)
        whole = len(classes) == 1
        for idx_list in classes.values():
            idx = np.array(idx_list)
            members = [laws[i] for i in idx_list]
            l_sub = l_nominal[idx]
            l_map = float(l_sub[0]) if np.all(l_sub == l_sub[0]) else l_sub
            try:
                law = stack(members)
                self.groups.append((None if whole else idx, law, coordinate_map_for(law, l_map)))
            except UnstackableError:
                for j, i in enumerate(idx_list):
                    self.groups.append((np.array([i]), laws[i], coordinate_map_for(laws[i], float(l_sub[j]))))

    def __call__(self, x: ExplicitState, x_c_ref: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(v, status)`` of every run, ``(B,)`` arrays."""
        if len(self.groups) == 1 and self.groups[0][0] is None:  # one stacked law: no scatter
            _, law, cmap = self.groups[0]
            v, st = law(x if cmap is None else cmap(x), x_c_ref)
            v, st = np.asarray(v), np.asarray(st, dtype=np.int64)
            if v.shape != (self.n,):  # a law constant over the batch (e.g. a fixed output)
                v = np.broadcast_to(v, (self.n,))
            if st.shape != (self.n,):  # laws without events return a scalar status
                st = np.broadcast_to(st, (self.n,))
            return v, st
        ref = np.broadcast_to(np.asarray(x_c_ref, dtype=float), (self.n,))
        v = np.empty(self.n)
        status = np.zeros(self.n, dtype=np.int64)
        for idx, law, cmap in self.groups:
            xs = x if idx is None else ExplicitState(*(np.asarray(c)[idx] for c in x))
            vv, st = law(xs if cmap is None else cmap(xs), ref if idx is None else ref[idx])
            sel = slice(None) if idx is None else idx
            v[sel] = vv
            status[sel] = np.asarray(st, dtype=np.int64)
        return v, status
