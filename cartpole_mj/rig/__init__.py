"""Application: the same scheme on the real rig (or its emulator) inside the safety envelope.

* :mod:`~cartpole_mj.rig.session` - :func:`run_session`, a run with the safety envelope on.

The rig's side of the plant port (the wire format, :class:`~cartpole_mj.plant.rig.udp_plant.UDPPlant`,
the emulator, link statistics) is a plant: :mod:`cartpole_mj.plant.rig`.
"""
