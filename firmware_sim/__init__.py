"""firmware_sim: the simulated vehicle — truth plant, thrusters, sensors, device firmware, faults.

It imports only :mod:`rov_hil`'s contract, configuration and math helpers; its truth model keeps
its own (perturbed) parameters, so the controller's nominal model is allowed to be wrong.
"""
