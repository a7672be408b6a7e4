"""The hardware adapter: wire format, UDP plant, rig emulator, real-time statistics.

* :mod:`~cartpole_mj.plant.rig.wire` - the versioned binary packets (little endian, CRC-32);
* :mod:`~cartpole_mj.plant.rig.udp_plant` - :class:`UDPPlant`, the plant port over UDP (the rig is the clock);
* :mod:`~cartpole_mj.plant.rig.emulator` - :class:`RigEmulator`, MuJoCo behind the wire format (lockstep or
  real time), with watchdog and fault injection;
* :mod:`~cartpole_mj.plant.rig.stats` - latency, jitter, deadline misses and packet counters;
* :mod:`~cartpole_mj.rig.session` - :func:`run_session`, a run with the safety envelope on (the
  application; the rest lives in :mod:`cartpole_mj.plant.rig`).
"""

from cartpole_mj.plant.rig.emulator import FaultConfig, RigEmulator, read_command_log
from cartpole_mj.plant.rig.stats import LinkStats
from cartpole_mj.plant.rig.udp_plant import UDPPlant
from cartpole_mj.plant.rig.wire import EncoderScale, WireError

__all__ = ["EncoderScale", "FaultConfig", "LinkStats", "RigEmulator", "UDPPlant", "WireError",
           "read_command_log"]
