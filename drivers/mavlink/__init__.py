"""MAVLink drivers: the operator link to the topside GCS and the thruster I/O board."""
