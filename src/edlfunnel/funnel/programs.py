"""The sampled programs of a funnel's steps, and the re-solve rounds that both shape modes share.

Every step of a sampled-SOS funnel solves a program on samples of a variety: the slice's
boundary or ball times the lifted disturbance set (:class:`~edlfunnel.sampled.FunnelVariety`).
With fixed shapes the program bounds ĝ (:class:`~edlfunnel.sampled.StepCertifier`), with
optimised shapes it is the max-det SDP of the next shape
(:class:`~edlfunnel.sampled.ipm.MaxDetSDP`); either way

* the sample set of a variety is drawn once and its program built once, and reused by
  the following steps (their programs differ only in the values at the samples);
* a step whose check fails is solved again on twice the samples, at most ``max_rounds``
  times, and the larger set is kept for the following steps, but never grows past
  ``max_rounds`` doublings of the variety's first set: a check that fails step after step
  (a solver tolerance looser than ``tol``, say) must not double the samples at every step
  until memory runs out;
* each solve starts from the last solution on the same variety (consecutive steps are
  nearly alike: a fifth fewer interior-point iterations); a start that does not fit is
  ignored by the solvers;
* a variety whose samples depend on the step (the paper's disturbance sampling, whose
  points are Newton roots of the step's own stage) is drawn for that step alone.

:class:`StepPrograms` holds all of that for one funnel; :class:`StepResult` is what a
step of either mode gives back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from ..sampled.certificate import SampleSet
from ..sampled.varieties import FunnelVariety

__all__ = ["StepPrograms", "Solve", "Rounds", "StepResult"]


@dataclass(frozen=True)
class Solve:
    """What one solve of a step's program on one sample set gave.

    Attributes
    ----------
    ok : bool
        The solution passed its fresh-sample check.
    solution : object
        The solver's answer (a :class:`~edlfunnel.sampled.certificate.StepOutcome` or a
        :class:`~edlfunnel.sampled.ipm.ShapeSolution`).
    solve_time : float
        Seconds in the solver.
    warm : object or None
        What starts the next solve on this variety (None: keep the previous start).
    """

    ok: bool
    solution: Any
    solve_time: float
    warm: Any = None


@dataclass(frozen=True)
class Rounds:
    """The last solve of a step after its re-solve rounds.

    Attributes
    ----------
    solve : Solve
        The last solve (the one that passed, or the last one tried).
    sample_set : SampleSet
        Its samples.
    program : object
        Its program (a StepCertifier or a MaxDetSDP).
    rounds : int
        Re-solves on larger sample sets (0: the first solve decided).
    solves : int
        Solves in all.
    solve_time : float
        Seconds in the solver over all of them.
    """

    solve: Solve
    sample_set: SampleSet
    program: Any
    rounds: int
    solves: int
    solve_time: float


@dataclass(frozen=True)
class StepResult:
    """One certified (or failed) step k → k+1 of a sampled-SOS funnel, of either shape mode.

    Attributes
    ----------
    ok : bool
        The step's certificate checked out and its level passed every acceptance rule.
    failure : str
        Why not, for the reader ("" when ``ok``).
    ratio : float
        The certified level of the next slice over this one's: ρ_{k+1}/ρ_k with fixed
        shapes; with optimised shapes λ, the level of the image of the slice at the
        step's anchor in its own shape (NaN when no level was certified).
    variety : FunnelVariety
        The variety the certificate lives on (boundary or ball).
    injective : bool or None
        Whether the step's model was shown injective on the slice (None: not examined).
    rounds : Rounds or None
        The solves (None when the step failed before any).
    remainder : float
        What the bound of the step's remainder adds to the level (NaN without it).
    newton : dict
        The paper's disturbance sampling: counts of its Newton roots (else empty).
    taylor_models : float
        Taylor models of the step computed so far (NaN when the stage has none).
    next_shape : ndarray, shape (n, n), or None
        Optimised shapes: the next slice's shape at level 1 (None with fixed shapes, or
        when no shape was found).
    """

    ok: bool
    failure: str
    ratio: float
    variety: FunnelVariety
    injective: Optional[bool] = None
    rounds: Optional[Rounds] = None
    remainder: float = math.nan
    newton: dict = field(default_factory=dict)
    taylor_models: float = math.nan
    next_shape: Optional[np.ndarray] = None

    @property
    def solution(self):
        """The solver's answer of the last solve (None when none ran)."""
        return None if self.rounds is None else self.rounds.solve.solution

    @property
    def sample_set(self):
        """The samples of the last solve (None when none ran)."""
        return None if self.rounds is None else self.rounds.sample_set


class StepPrograms:
    """The sample sets and programs of one funnel, per variety, with re-solve rounds (module docstring).

    Parameters
    ----------
    options : SamplingSOSOptions
        Resolved; ``sample_factor`` or ``n_samples``, ``basis`` and ``max_rounds`` are read.
    degree : int
        Half-degree t of the Gram basis.
    rng : numpy.random.Generator
        Draws every sample set, in the order the steps ask for them.
    build : callable
        ``build(sample_set)`` returns the program on those samples.
    """

    def __init__(self, options, degree, rng, build: Callable):
        self.options, self.degree, self.rng, self.build = options, degree, rng, build
        self.requested = float(options.sample_factor) if options.n_samples is None else int(options.n_samples)
        self._kept, self._first, self._warm = {}, {}, {}

    def _draw(self, variety, count, hilbert=None):
        if isinstance(variety, FunnelVariety):
            sample_set = SampleSet.draw(variety.sphere_product, self.degree, self.options.basis, count, self.rng,
                                        variety.slack_indices, hilbert)
        else:  # a variety of one step (SampledVariety), no slack coordinates
            sample_set = SampleSet.draw(variety, self.degree, self.options.basis, count, self.rng)
        return sample_set, self.build(sample_set)

    def solve(self, key, variety, attempt, per_step=False):
        """Solve a step's program, again on twice the samples while its check fails (module docstring).

        Parameters
        ----------
        key : hashable
            The variety's name among the funnel's (e.g. whether it is the ball); the warm
            start and the kept sample set belong to it.
        variety : FunnelVariety or SampledVariety
            What to sample.
        attempt : callable
            ``attempt(sample_set, program, warm)`` solves and checks once, returning a
            :class:`Solve`.
        per_step : bool
            The variety belongs to this step alone: draw it now, and keep nothing.

        Returns
        -------
        Rounds
        """
        if per_step or key not in self._kept:
            entry = self._draw(variety, self.requested)
            first = entry[0].samples.shape[0]
            if not per_step:
                self._kept[key], self._first[key] = entry, first
        else:
            entry, first = self._kept[key], self._first[key]
        # A per-step set is drawn afresh each round and lives one step: only the rounds limit it
        # (its sampler may return more points than asked, so a cap on its size would bind early).
        largest = math.inf if per_step else first * 2 ** self.options.max_rounds
        rounds = solves = 0
        solve_time = 0.0
        while True:
            sample_set, program = entry
            solved = attempt(sample_set, program, self._warm.get(key))
            if solved.warm is not None:
                self._warm[key] = solved.warm
            solves += 1
            solve_time += solved.solve_time
            size = sample_set.samples.shape[0]
            if solved.ok or rounds >= self.options.max_rounds or size >= largest:
                break
            rounds += 1
            entry = self._draw(variety, int(min(2 * size, largest)), None if per_step else sample_set.hilbert)
            if not per_step:
                self._kept[key] = entry
        return Rounds(solved, sample_set, program, rounds, solves, solve_time)
