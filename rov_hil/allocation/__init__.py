"""Thrust allocation: what the thrusters can do (effectiveness B) apart from how to split a demand
(the allocator), and the force ↔ command maps of the thrusters."""
