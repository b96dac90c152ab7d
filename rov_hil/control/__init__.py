"""Controllers and references: the adaptive sliding-mode controller of Hoang & Kreuzer (asmc), the
fixed-gain SMC and PID baselines, reference trajectories and the operator modes."""
