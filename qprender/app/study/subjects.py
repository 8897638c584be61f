"""Simulated subjects: finger stiffness, damping and segment lengths sampled from the ranges
of docs/simulator.md, one seeded generator per subject (so a subject does not depend on how many
others are drawn, or on how the study is spread over processes)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...arrays import FloatArray


@dataclass(frozen=True)
class Population:
    """Uniform ranges subjects are drawn from (per joint where it applies).

    Attributes:
        stiffness: passive joint stiffness K_f [N·m/rad] (healthy 0.03–0.05), drawn per
            joint.
        damping: joint damping D_f [N·m·s/rad] (0.002–0.01).
        L1_mm, L2_mm: proximal and middle phalanx lengths [mm] (surrogate 45, 25).
        pip_ratio: when given, the PIP's stiffness is this many times the MCP's (drawn),
            in place of its own draw: a hypertonic finger whose distal joint is the stiffer.
        coupling: the correlation ρ of the two joints' stiffness, K₁₂ = ρ·√(K₁₁K₂₂),
            |ρ| < 1 (a flexor that crosses both joints couples them); 0 by default.
    """

    stiffness: tuple[float, float] = (0.03, 0.05)
    damping: tuple[float, float] = (0.002, 0.01)
    L1_mm: tuple[float, float] = (42.0, 48.0)
    L2_mm: tuple[float, float] = (22.0, 28.0)
    pip_ratio: tuple[float, float] | None = None
    coupling: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not -1.0 < self.coupling[0] <= self.coupling[1] < 1.0:
            raise ValueError(f"coupling must be [low, high] within (−1, 1), got "
                             f"{list(self.coupling)}")

    def nominal(self, n: int = 2) -> Subject:
        """The population's mid-range subject (index −1)."""
        stiffness = np.full(n, np.mean(self.stiffness))
        if self.pip_ratio is not None:
            stiffness[1::2] = stiffness[0::2] * np.mean(self.pip_ratio)
        return Subject(-1, stiffness, np.full(n, np.mean(self.damping)),
                       float(np.mean(self.L1_mm)), float(np.mean(self.L2_mm)), 0,
                       float(np.mean(self.coupling)))


@dataclass(frozen=True)
class Subject:
    """One simulated subject (a single finger, n joints).

    Attributes:
        index: position in the study (−1 for the nominal subject).
        stiffness, damping: per joint [N·m/rad], [N·m·s/rad].
        L1_mm, L2_mm: phalanx lengths [mm].
        seed: the simulator's noise seed for this subject.
        coupling: ρ of the stiffness matrix (`stiffness_matrix`).
    """

    index: int
    stiffness: FloatArray
    damping: FloatArray
    L1_mm: float
    L2_mm: float
    seed: int
    coupling: float = 0.0

    @property
    def stiffness_matrix(self) -> FloatArray:
        """K_f [N·m/rad]: ``stiffness`` on the diagonal, ρ·√(K₁₁K₂₂) between the two joints
        of the finger."""
        K = np.diag(self.stiffness)
        if self.coupling:
            K[0, 1] = K[1, 0] = self.coupling * np.sqrt(K[0, 0] * K[1, 1])
        return K


def sample_subject(population: Population, seed: int, index: int, n: int = 2,
                   finger: int = 0) -> Subject:
    """Subject ``index`` of a study seeded with ``seed``: always the same subject. On a hand,
    ``finger`` > 0 draws that finger of the subject (finger 0 is the one-finger study's
    subject ``index``)."""
    rng = np.random.default_rng([seed, index] if finger == 0 else [seed, index, finger])

    def draw(lo_hi: tuple[float, float], size: int | None = None) -> FloatArray:
        return np.asarray(rng.uniform(lo_hi[0], lo_hi[1], size), dtype=np.float64)

    stiffness, damping = draw(population.stiffness, n), draw(population.damping, n)
    L1, L2 = float(draw(population.L1_mm)), float(draw(population.L2_mm))
    seed_ = int(rng.integers(2**31))
    # drawn after everything a default population draws, so that its subjects stay the same
    if population.pip_ratio is not None:
        stiffness[1] = stiffness[0] * float(draw(population.pip_ratio))
    coupling = float(draw(population.coupling)) if population.coupling != (0.0, 0.0) else 0.0
    return Subject(index, stiffness, damping, L1, L2, seed_, coupling)


def sample_subjects(population: Population, count: int, seed: int,
                    n: int = 2) -> list[Subject]:
    """Subjects 0 … count − 1."""
    return [sample_subject(population, seed, i, n) for i in range(count)]


def sample_hand(population: Population, seed: int, index: int, fingers: int,
                n: int = 2) -> tuple[Subject, ...]:
    """The fingers of subject ``index`` (each drawn independently from the population)."""
    return tuple(sample_subject(population, seed, index, n, f) for f in range(fingers))
