"""rov_hil: the control core of the ROV hardware-in-the-loop stack.

Model, kinematics, estimation, control, allocation, the loop, the message and key contract and the
configuration loader. This package imports neither :mod:`drivers` nor :mod:`firmware_sim`; they
import its contract modules.
"""

__version__ = "0.1.0"
