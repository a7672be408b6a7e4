"""Layer 1, core records: physical parameters, coordinates, energies, references.

Imports only :mod:`cartpole_mj.schema` (validation) and the standard library / numpy. Everything above
builds on these records: :mod:`.params` (``PlantParams``, ``Physical``, gains), :mod:`.coords` (explicit
and implicit states, the coordinate map (6.3)), :mod:`.energy` (the pendulum energy (4.5)),
:mod:`.reference` (cart reference schedules) and :mod:`._math` (one arithmetic for floats and arrays).
"""
