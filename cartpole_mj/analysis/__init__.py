"""Layer 7, analysis: studies of a system that run simulations (region of attraction, ...).

An analysis takes objects (a law, a plant), never names: the registry that turns names into objects
sits above, in :mod:`cartpole_mj.compose`. Imports the simulation layer and everything below it.
"""
