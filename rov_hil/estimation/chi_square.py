"""Quantiles of the χ² distribution, for the innovation gates and the NEES band.

The quantile is the inverse of the regularised lower incomplete gamma function,
x = 2 P⁻¹(k/2, p) for k degrees of freedom (Abramowitz & Stegun 26.4.19), which is how
``scipy.stats.chi2.ppf`` computes it. Taken from ``scipy.special`` directly: importing
``scipy.stats`` costs every process that builds an estimator over half a second.
"""

from __future__ import annotations

from scipy.special import gammaincinv


def quantile(probability: float, dof: int) -> float:
    """x with P(χ²_dof ≤ x) = probability, 0 < probability < 1, dof ≥ 1.

    Raises
    ------
    ValueError
        ``probability`` outside (0, 1) or ``dof`` < 1: no finite quantile.
    """
    if not 0.0 < probability < 1.0 or dof < 1:
        raise ValueError(f"χ² quantile needs 0 < probability < 1 and dof ≥ 1, got {probability}, {dof}")
    return float(2.0 * gammaincinv(0.5 * dof, probability))
