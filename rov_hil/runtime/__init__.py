"""The runtime: clocks, the fixed-rate loop, the control core, recorders."""
