"""Layer 8, composition: names to objects, and the library's run call.

:mod:`.registry` (laws and stabilisers by name, scheme assembly), :mod:`.robust` (the robust preset,
the basin selector's gates), :mod:`.basin` (the basin estimate of a stabiliser by name),
:mod:`.optimal_swingup` / :mod:`.adaptive` (laws whose factory designs on a model), :mod:`.simulate`
(``RunConfig``, ``simulate``, ``simulate_batch``). Imports every layer below; the applications above
(CLI, sweeps, rig sessions, identification, environments, viewer) import it.
"""
