"""The rig's side of the plant port: wire format, UDP plant, rig emulator, real-time statistics."""
