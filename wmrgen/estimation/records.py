"""What the IMM filter returns: one step (IMMStep) and a whole run (IMMRun)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import Layout


@dataclass
class IMMStep:
    """What one step found: mode probabilities, per wheel the probability that it slides,
    the alarm (the largest of these above the threshold), per mode the log-likelihood and
    NIS of its innovation."""

    probabilities: dict
    p_slide: dict
    alarm: bool
    loglik: np.ndarray
    nis: np.ndarray


@dataclass
class IMMRun:
    """A whole run of the filter: per sample (N) the combined estimate z (N, n), its
    covariance (N, n, n), the mode probabilities (N, M), per wheel P(slides) (N, n_w),
    the NIS of the most probable mode, the friction lower bound (N, n_f)."""

    t: np.ndarray
    z: np.ndarray
    Pz: np.ndarray
    prob: np.ndarray
    p_slide: np.ndarray
    nis: np.ndarray
    mu_lower: np.ndarray
    layout: Layout
    modes: tuple
    wheels: tuple
    p_jump: np.ndarray | None = None

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.einsum("nii->ni", self.Pz), 0.0))

    def column(self, label: str) -> np.ndarray:
        return self.z[:, self.layout.z_index(label)]

    def alarm(self, threshold: float = 0.97) -> np.ndarray:
        return self.p_slide.max(axis=1) > threshold
