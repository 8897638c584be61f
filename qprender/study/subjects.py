"""Simulated subjects: finger stiffness, damping and segment lengths sampled from the ranges
of docs/simulator.md, one seeded generator per subject (so a subject does not depend on how many
others are drawn, or on how the study is spread over processes)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..state import FloatArray


@dataclass(frozen=True)
class Population:
    """Uniform ranges subjects are drawn from (per joint where it applies).

    Attributes:
        stiffness: passive joint stiffness K_f [N·m/rad] (healthy 0.03–0.05).
        damping: joint damping D_f [N·m·s/rad] (0.002–0.01).
        L1_mm, L2_mm: proximal and middle phalanx lengths [mm] (surrogate 45, 25).
    """

    stiffness: tuple[float, float] = (0.03, 0.05)
    damping: tuple[float, float] = (0.002, 0.01)
    L1_mm: tuple[float, float] = (42.0, 48.0)
    L2_mm: tuple[float, float] = (22.0, 28.0)

    def nominal(self, n: int = 2) -> Subject:
        """The population's mid-range subject (index −1)."""
        return Subject(-1, np.full(n, np.mean(self.stiffness)), np.full(n, np.mean(self.damping)),
                       float(np.mean(self.L1_mm)), float(np.mean(self.L2_mm)), 0)


@dataclass(frozen=True)
class Subject:
    """One simulated subject (a single finger, n joints).

    Attributes:
        index: position in the study (−1 for the nominal subject).
        stiffness, damping: per joint [N·m/rad], [N·m·s/rad].
        L1_mm, L2_mm: phalanx lengths [mm].
        seed: the simulator's noise seed for this subject.
    """

    index: int
    stiffness: FloatArray
    damping: FloatArray
    L1_mm: float
    L2_mm: float
    seed: int


def sample_subject(population: Population, seed: int, index: int, n: int = 2) -> Subject:
    """Subject ``index`` of a study seeded with ``seed``: always the same subject."""
    rng = np.random.default_rng([seed, index])

    def draw(lo_hi: tuple[float, float], size: int | None = None) -> FloatArray:
        return np.asarray(rng.uniform(lo_hi[0], lo_hi[1], size), dtype=np.float64)

    stiffness, damping = draw(population.stiffness, n), draw(population.damping, n)
    L1, L2 = float(draw(population.L1_mm)), float(draw(population.L2_mm))
    return Subject(index, stiffness, damping, L1, L2, int(rng.integers(2**31)))


def sample_subjects(population: Population, count: int, seed: int,
                    n: int = 2) -> list[Subject]:
    """Subjects 0 … count − 1."""
    return [sample_subject(population, seed, i, n) for i in range(count)]
