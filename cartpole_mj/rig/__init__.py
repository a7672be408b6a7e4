"""The hardware adapter: wire format, UDP plant, rig emulator, real-time statistics.

* :mod:`~cartpole_mj.rig.wire` - the versioned binary packets (little endian, CRC-32);
* :mod:`~cartpole_mj.rig.udp_plant` - :class:`UDPPlant`, the plant port over UDP (the rig is the clock);
* :mod:`~cartpole_mj.rig.emulator` - :class:`RigEmulator`, MuJoCo behind the wire format (lockstep or
  real time), with watchdog and fault injection;
* :mod:`~cartpole_mj.rig.stats` - latency, jitter, deadline misses and packet counters;
* :mod:`~cartpole_mj.rig.session` - :func:`run_session`, a run with the safety envelope on.
"""

from .emulator import FaultConfig, RigEmulator, read_command_log
from .stats import LinkStats
from .udp_plant import UDPPlant
from .wire import EncoderScale, WireError

__all__ = ["EncoderScale", "FaultConfig", "LinkStats", "RigEmulator", "UDPPlant", "WireError",
           "read_command_log"]
