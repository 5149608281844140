"""Neural posterior estimation (``sbi``'s NPE) of the free parameters given the paper's statistics.

Why ``sbi``: a simulated pilot of 18 takes minutes of CPU, so a calibration affords hundreds of simulations, not
the tens of thousands an ABC sampler spends on rejected ones; NPE learns the posterior from every simulation
(a conditional normalising flow, ``maf``, trained on (parameters, statistics) pairs) and runs on the torch the
project already pins. Rounds are truncated sequential NPE (TSNPE, Deistler et al. 2022): round 1 draws from the
prior, each later round from the prior restricted to where the last round's posterior at the paper's
statistics has mass (``RestrictedPrior`` with ``get_density_thresholder``), and every round trains on all the
simulations so far with the plain NPE loss, which that truncation keeps valid.

The prior is uniform on each parameter's [low, high]. The statistics are given to the network as
``study.calibration.statistics.transformed`` makes them (the logarithm of F and p values), z-scored by sbi; a
simulation whose statistics are not all finite is left out of the training.

The posterior is conditioned only on the statistics the training simulations cover (``uncovered_statistics``):
a statistic that every simulation gave the same value (a failure count no simulated pilot ever had) says nothing
about the parameters, and one whose paper value lies outside the range of all the simulations' (the paper's 2
failures where the simulations had at most 1) puts the paper's statistics where the network never saw data: sbi
z-scores each statistic by its spread over the simulations, so such a value reaches the network tens to millions
of standard deviations out, and the posterior at the paper's statistics is whatever the network extrapolates to
there (tests/calibration/test_inference.py: an interval of [0.07, 0.92] for a parameter the other statistics pin
down; docs/calibration.md).
Leaving them out gives the posterior given the other statistics; the report names them, and their targets show
how far the model is from the paper there.

Every random step is seeded (the draws of a round, the network's initialisation and batches, the posterior's
samples) and runs on one torch thread, so the same simulations give the same posterior: a resumed run ends where
an uninterrupted one does.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from study.calibration.spec import Parameter
from study.errors import UserError

HIDDEN_FEATURES = 32
TRANSFORMS = 3
BATCH_SIZE = 50
SUPPORT_SAMPLES = 20_000
TRUNCATION_QUANTILE = 1e-4


@contextlib.contextmanager
def _deterministic(seed: int) -> Iterator[None]:
    """Seed torch and run on one thread (a thread count changes the sums' order) for the block."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        torch.set_num_threads(threads)


class _NoTracker:
    """sbi's training tracker that keeps nothing: its default writes TensorBoard logs into ./sbi-logs."""

    log_dir: str | None = None

    def log_metric(self, name: str, value: float, step: int | None = None) -> None:
        pass

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        pass

    def log_params(self, params: dict[str, Any]) -> None:
        pass

    def add_figure(self, name: str, figure: Any, step: int | None = None) -> None:
        pass

    def flush(self) -> None:
        pass


def _prior(parameters: Sequence[Parameter]) -> Any:
    import torch
    from sbi.utils import BoxUniform

    return BoxUniform(low=torch.tensor([p.low for p in parameters], dtype=torch.float32),
                      high=torch.tensor([p.high for p in parameters], dtype=torch.float32))


def draw_prior(parameters: Sequence[Parameter], n: int, seed: int) -> np.ndarray:
    """n parameter vectors (rows, in the parameters' order) from the uniform prior."""
    rng = np.random.default_rng(seed)
    low = np.array([p.low for p in parameters])
    high = np.array([p.high for p in parameters])
    return np.asarray(low + (high - low) * rng.random((n, len(parameters))))


def uncovered_statistics(x: np.ndarray, observed: Sequence[float]) -> tuple[int, ...]:
    """The columns of ``x`` (rows: simulations' transformed statistics) the posterior leaves out of the network's
    input: those holding one value in every row, and those whose ``observed`` value lies outside the rows' range."""
    if len(x) == 0:
        return ()
    obs = np.asarray(observed, dtype=float)
    constant = np.all(x == x[0], axis=0)
    outside = (obs < x.min(axis=0)) | (obs > x.max(axis=0))
    return tuple(int(j) for j in np.flatnonzero(constant | outside))


class Posterior:
    """The posterior of the parameters at the paper's statistics ``observed`` (transformed), trained on the
    simulations (theta: rows of parameters; x: rows of transformed statistics). ``uncovered``: the statistics'
    indices left out of the network's input, because the valid simulations do not cover them
    (``uncovered_statistics``)."""

    def __init__(self, parameters: Sequence[Parameter], theta: np.ndarray, x: np.ndarray, observed: Sequence[float],
                 seed: int, max_epochs: int) -> None:
        import torch
        from sbi.inference import NPE
        from sbi.neural_nets import posterior_nn

        self.parameters = tuple(parameters)
        valid = np.all(np.isfinite(x), axis=1)
        if valid.sum() < max(4, 2 * len(parameters)):
            raise UserError(f"only {int(valid.sum())} of {len(x)} simulations gave every target's statistic; too "
                            "few to fit (a target the simulated pilots cannot compute?)")
        self.uncovered = uncovered_statistics(x[valid], observed)
        used = [j for j in range(x.shape[1]) if j not in self.uncovered]
        if not used:
            raise UserError(f"no target's statistic is covered by the {int(valid.sum())} simulations (each was the "
                            "same in all of them, or the paper's value lies outside all of theirs): nothing to fit "
                            "the parameters to (do the free parameters reach what the targets measure?)")
        self.prior = _prior(parameters)
        self.observed = torch.tensor(np.asarray(observed, dtype=np.float32)[used]).reshape(1, -1)
        with _deterministic(seed):
            builder = posterior_nn(model="maf", hidden_features=HIDDEN_FEATURES, num_transforms=TRANSFORMS)
            inference = NPE(self.prior, density_estimator=builder, show_progress_bars=False, tracker=_NoTracker())
            inference.append_simulations(torch.tensor(theta[valid], dtype=torch.float32),
                                         torch.tensor(x[valid][:, used], dtype=torch.float32))
            with contextlib.redirect_stdout(io.StringIO()):  # "Neural network successfully converged ..."
                estimator = inference.train(force_first_round_loss=True, max_num_epochs=max_epochs,
                                            training_batch_size=min(BATCH_SIZE, max(2, int(valid.sum()) // 4)))
            self.posterior = inference.build_posterior(estimator).set_default_x(self.observed)
        self.simulations_used = int(valid.sum())

    def sample(self, n: int, seed: int) -> np.ndarray:
        """n draws from the posterior (rows, in the parameters' order)."""
        with _deterministic(seed):
            draws = self.posterior.sample((n,), show_progress_bars=False)
        return np.asarray(draws.numpy(), dtype=float)

    def truncated_draws(self, n: int, seed: int) -> np.ndarray:
        """n draws from the prior restricted to the posterior's highest-density region (all but its
        ``TRUNCATION_QUANTILE`` tail): the next round's parameters."""
        from sbi.utils import RestrictedPrior, get_density_thresholder

        with _deterministic(seed):
            accept = get_density_thresholder(self.posterior, quantile=TRUNCATION_QUANTILE,
                                             num_samples_to_estimate_support=SUPPORT_SAMPLES)
            proposal = RestrictedPrior(self.prior, accept, sample_with="rejection")
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                draws = proposal.sample((n,), show_progress_bars=False)
        return np.asarray(draws.numpy(), dtype=float)
