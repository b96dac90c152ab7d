"""Environmental disturbance of the truth plant: "a harmonic function with a constant part"
(Hoang & Kreuzer §5), per body axis: d(t) = d0 + d1 sin(Ω t + φ0) [N, N·m]."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HarmonicDisturbance:
    """d(t) = d0 + d1 ⊙ sin(Ω t + φ0), body frame, entering as M ν̇ + … + d = τ_v (paper eq. 1)."""

    constant: np.ndarray  # d0 [N, N·m]
    amplitude: np.ndarray  # d1 [N, N·m]
    frequency: np.ndarray  # Ω [rad/s]
    phase: np.ndarray  # φ0 [rad]

    def __call__(self, t: float) -> np.ndarray:
        return self.constant + self.amplitude * np.sin(self.frequency * t + self.phase)

    @classmethod
    def none(cls) -> "HarmonicDisturbance":
        z = np.zeros(6)
        return cls(z, z, z, z)

    @classmethod
    def random(cls, rng: np.random.Generator, constant_max, amplitude_max, freq_range) -> "HarmonicDisturbance":
        """Parameters varied per seed: d0 ~ U(−c, c), d1 ~ U(0, a), Ω ~ U(range), φ0 ~ U(0, 2π)."""
        c = np.asarray(constant_max, dtype=float)
        a = np.asarray(amplitude_max, dtype=float)
        lo, hi = freq_range
        return cls(
            constant=rng.uniform(-c, c),
            amplitude=rng.uniform(0.0, a),
            frequency=rng.uniform(lo, hi, size=6),
            phase=rng.uniform(0.0, 2 * np.pi, size=6),
        )
