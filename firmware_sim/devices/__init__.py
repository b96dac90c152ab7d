"""Simulated device firmware: ESCs, arm encoder, IMU, depth sensor (DroneCAN) and a MAVLink I/O board.

Devices translate bus traffic ↔ per-thruster normalized output and sensor values ↔ frames or packets.
They take time as an argument and never touch a bus themselves; the truth plant reads their outputs.
"""
