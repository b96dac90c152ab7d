"""Run reports: metrics of a time series and the paper-style figures (used by the CLI only)."""
