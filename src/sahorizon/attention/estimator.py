"""Spatial Attention from score networks (paper eqs. 15 and 17).

``Att(o) = E_{a~π(·|o)} ||∇_o log π(a|o)||²`` with, by Bayes' rule,
``∇_o log π(a|o) = ∇_o log p(o|a) − ∇_o log p(o)``. Both scores come from one
:class:`~sahorizon.attention.score.ScoreNet` (conditional and null condition), read at a small
noise level ``label_sigma`` chosen on held-out pairs: the smallest σ of ``sigma_grid`` at which
the conditional model denoises the held-out observations better than the unconditional one. At
a σ where it does not, the score difference measures the conditional model's generalisation
error rather than the demonstrator, and SA would be noise (issue C's probe). SA scales like
``1/σ²``, so values read at different σ are never mixed.

Spaces: the networks see ``x = normalize(o)`` (per-dimension min–max to ``[-1, 1]`` with a
floor on each range, so a near-constant dimension is not blown up). ``space="normalized"``
returns ``||∇_x log π||²``; ``space="raw"`` applies the chain rule
``∇_o = diag(dx/do) ∇_x`` with ``dx/do = 2 / (hi − lo)`` per dimension.

Training lives in :mod:`sahorizon.training.scores` (the one training loop; this package imports
nothing from ``sahorizon.training``). Public API::

    est = fit_estimator(obs, actions, config=None, seed=0)   # sahorizon.training.scores; (N, D_o), (N, D_a)
    att = est.attention(obs, actions, space="raw")                           # (N,)
    est.save(dir); SpatialAttentionEstimator.load(dir)
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sahorizon.attention.score import ScoreNet, ScoreNetConfig
from sahorizon.config import check_fields
from sahorizon.data.normalizer import MinMaxNormalizer
from sahorizon.model_dir import WEIGHTS_FILE, CheckpointError, load_model_dir, save_model_dir


@dataclass(frozen=True)
class EstimatorConfig:
    """Training and read-out settings of the score model.

    ``obs_min_range`` / ``action_min_range``: floor on each dimension's range in raw units
    (scalar or one value per dimension); ``null_prob``: fraction of training rows that get the
    null condition; ``label_sigma``: read SA at this σ instead of choosing it on held-out pairs;
    ``min_gain``: relative held-out DSM gain of conditional over unconditional that a σ needs
    (besides being two standard errors above zero, the guard that binds on real demos, whose gains
    are noisy): 0.5 %. At 1 % the analytic ``product`` case (seed 2) skipped σ 0.03 (gain 0.6 %)
    and read SA at 0.05, where smoothing pulls it to 0.66 of the truth; the shipped Lift and Can
    score models choose the same σ at either value (0.2 and 0.03).
    ``jacobian_penalty``: weight of a smoothness term added to the denoising loss,
    :meth:`~sahorizon.attention.score.ScoreNet.jacobian_penalty` on ``jacobian_rows`` rows of each
    batch (the SA paper's authors regularise their score model so; their exact term is not public,
    so this is our reading: Jacobian regularisation of the network's output in its input). 0: off.
    """

    hidden: int = 512
    depth: int = 4
    steps: int = 4000
    batch_size: int = 512
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    null_prob: float = 0.2
    sigma_min: float = 0.02
    sigma_max: float = 10.0
    sigma_grid: tuple[float, ...] = (0.02, 0.03, 0.05, 0.1, 0.2, 0.5)
    label_sigma: float | None = None
    min_gain: float = 0.005
    valid_fraction: float = 0.1
    heldout_noise_draws: int = 8
    obs_min_range: float | tuple[float, ...] = 1e-3
    action_min_range: float | tuple[float, ...] = 0.02
    ema_decay: float = 0.999
    jacobian_penalty: float = 0.0
    jacobian_rows: int = 64
    threads: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma_grid", tuple(float(s) for s in self.sigma_grid))
        for name in ("obs_min_range", "action_min_range"):
            value = getattr(self, name)
            if isinstance(value, (list, tuple, np.ndarray)):
                object.__setattr__(self, name, tuple(float(v) for v in value))
        for name in ("hidden", "depth", "steps", "batch_size", "heldout_noise_draws", "threads", "jacobian_rows"):
            if getattr(self, name) < 1:
                raise ValueError(f"EstimatorConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.null_prob < 1.0:
            raise ValueError(f"null_prob must be in [0, 1), got {self.null_prob}")
        if not 0.0 < self.valid_fraction < 1.0:
            raise ValueError(f"valid_fraction must be in (0, 1), got {self.valid_fraction}")
        if not self.sigma_grid or any(not self.sigma_min <= s <= self.sigma_max for s in self.sigma_grid):
            raise ValueError(f"sigma_grid {self.sigma_grid} must be non-empty and inside [{self.sigma_min}, {self.sigma_max}]")
        if self.jacobian_penalty < 0:
            raise ValueError(f"jacobian_penalty must be >= 0, got {self.jacobian_penalty}")
        if self.label_sigma is not None and self.label_sigma <= 0:
            raise ValueError(f"label_sigma must be positive, got {self.label_sigma}")
        if self.lr <= 0 or self.weight_decay < 0 or self.warmup_steps < 0 or not 0 <= self.ema_decay < 1:
            raise ValueError("need lr > 0, weight_decay >= 0, warmup_steps >= 0 and ema_decay in [0, 1)")

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EstimatorConfig:
        check_fields(cls, data)
        return cls(**data)


@dataclass(frozen=True)
class HeldoutRow:
    """Held-out weighted DSM loss at one σ (same noise draws for both models)."""

    sigma: float
    conditional: float
    unconditional: float
    gain_stderr: float = 0.0  # standard error of ``gain`` over the held-out rows

    @property
    def gain(self) -> float:
        """Relative improvement of the conditional model; > 0 means the action condition helps."""
        return (self.unconditional - self.conditional) / self.unconditional


@dataclass
class FitReport:
    heldout: list[HeldoutRow] = field(default_factory=list)
    label_sigma: float = float("nan")
    chosen_by: str = ""  # "config", "held-out gain", or "fallback: largest gain (no σ helped)"
    train_rows: int = 0
    valid_rows: int = 0
    final_loss: float = float("nan")


class SpatialAttentionEstimator:
    """Score model + normaliser + the σ at which SA is read. Build with :meth:`fit` or :meth:`load`."""

    def __init__(self, net: ScoreNet, normalizer: MinMaxNormalizer, config: EstimatorConfig, report: FitReport):
        self.net = net.eval().requires_grad_(False)
        self.normalizer = normalizer
        self.config = config
        self.report = report

    @property
    def label_sigma(self) -> float:
        return self.report.label_sigma

    @property
    def obs_dim(self) -> int:
        return self.normalizer.dims["obs"]

    @property
    def action_dim(self) -> int:
        return self.normalizer.dims["action"]

    # ------------------------------------------------------------------ fit

    @classmethod
    def from_training(cls, net: ScoreNet, normalizer: MinMaxNormalizer, config: EstimatorConfig, report: FitReport,
                      obs_valid: np.ndarray, actions_valid: np.ndarray, seed: int = 0) -> SpatialAttentionEstimator:
        """The estimator of a trained score net (``sahorizon.training.scores.fit_estimator``).

        Fills ``report`` with the held-out DSM loss per σ of ``config.sigma_grid`` on the held-out
        pairs ``obs_valid`` ``(M, D_o)``, ``actions_valid`` ``(M, D_a)`` (raw units) and the
        ``label_sigma`` chosen from it.
        """
        est = cls(net, normalizer, config, report)
        report.heldout = est.heldout(obs_valid, actions_valid, seed=seed)
        report.label_sigma, report.chosen_by = choose_sigma(report.heldout, config)
        return est

    # ------------------------------------------------------------------ read-out

    def attention(self, obs: np.ndarray, actions: np.ndarray, space: str = "raw", sigma: float | None = None,
                  norm: str = "squared", batch_size: int = 8192) -> np.ndarray:
        """``(N,)`` values of ``||∇_o log π(a|o)||²`` per pair (``norm="plain"``: without the square)."""
        grads = self.log_prob_gradient(obs, actions, space=space, sigma=sigma, batch_size=batch_size)
        sq = np.sum(grads**2, axis=-1)
        if norm == "squared":
            return sq
        if norm == "plain":
            return np.sqrt(sq)
        raise ValueError(f"norm must be 'squared' or 'plain', got {norm!r}")

    def log_prob_gradient(self, obs: np.ndarray, actions: np.ndarray, space: str = "raw", sigma: float | None = None,
                          batch_size: int = 8192) -> np.ndarray:
        """``∇_o log π(a|o) = s(o|a) − s(o)`` ``(N, D_o)`` at noise level ``sigma`` (default ``label_sigma``)."""
        if space not in ("raw", "normalized"):
            raise ValueError(f"space must be 'raw' or 'normalized', got {space!r}")
        obs, actions = check_pairs(obs, actions, self.obs_dim, self.action_dim)
        sigma = self.label_sigma if sigma is None else float(sigma)
        x = self.normalizer.normalize("obs", torch.from_numpy(obs).float())
        c = self.normalizer.normalize("action", torch.from_numpy(actions).float())
        out = []
        with torch.no_grad(), torch_threads(self.config.threads):
            for i in range(0, len(x), batch_size):
                xb, cb = x[i:i + batch_size], c[i:i + batch_size]
                s = torch.full((len(xb),), sigma)
                out.append(self.net.score(xb, s, cb) - self.net.score(xb, s, None))  # (b, D_o)
        grad = torch.cat(out).double().numpy() if out else np.zeros((0, self.obs_dim))
        if space == "raw":
            lo, hi = self.normalizer.bounds("obs")
            grad = grad * (2.0 / (hi - lo)).numpy()[None]  # dx/do, per dimension
        return grad

    def heldout(self, obs: np.ndarray, actions: np.ndarray, sigmas: Sequence[float] | None = None,
                seed: int = 0) -> list[HeldoutRow]:
        """Weighted DSM loss of conditional vs unconditional on the pairs given, per σ."""
        obs, actions = check_pairs(obs, actions, self.obs_dim, self.action_dim)
        x = self.normalizer.normalize("obs", torch.from_numpy(obs).float())
        c = self.normalizer.normalize("action", torch.from_numpy(actions).float())
        return self._heldout_rows(x, c, tuple(sigmas or self.config.sigma_grid), seed)

    def _heldout_rows(self, x: torch.Tensor, c: torch.Tensor, sigmas: Sequence[float], seed: int) -> list[HeldoutRow]:
        gen = torch.Generator().manual_seed(seed + 1)
        k = self.config.heldout_noise_draws
        rows = []
        with torch.no_grad(), torch_threads(self.config.threads):
            for sigma in sigmas:
                s = torch.full((len(x),), float(sigma))
                cond = torch.zeros(len(x), dtype=torch.float64)
                uncond = torch.zeros(len(x), dtype=torch.float64)
                for _ in range(k):
                    noise = torch.randn(x.shape, generator=gen)
                    cond += self.net.dsm_loss(x, s, noise, c, reduce=False).double() / k
                    uncond += self.net.dsm_loss(x, s, noise, None, reduce=False).double() / k
                mean_u = float(uncond.mean())
                stderr = float((uncond - cond).std() / math.sqrt(len(x))) / mean_u if len(x) > 1 else float("inf")
                rows.append(HeldoutRow(float(sigma), float(cond.mean()), mean_u, stderr))
        return rows

    # ------------------------------------------------------------------ persistence

    def save(self, directory: str | Path) -> Path:
        """A model folder (:mod:`sahorizon.model_dir`): the score net, the normaliser, the fit report."""
        meta = {"estimator": self.config.to_dict(), "score_net": self.net.config.to_dict(),
                "report": asdict(self.report)}
        return save_model_dir(directory, self.net.state_dict(), self.normalizer.state_dict(), meta)

    @classmethod
    def load(cls, directory: str | Path) -> SpatialAttentionEstimator:
        meta, weights, norm = load_model_dir(directory, "score model", required=("estimator", "score_net", "report"),
                                             hint=" (train one with `sahorizon train scores`)")
        config = EstimatorConfig.from_dict(meta["estimator"])
        net = ScoreNet(ScoreNetConfig.from_dict(meta["score_net"]))
        net.load_state_dict(weights, strict=True)
        normalizer = MinMaxNormalizer.from_state_dict(norm)
        if normalizer.dims != {"obs": net.config.obs_dim, "action": net.config.cond_dim}:
            raise CheckpointError(f"{Path(directory) / WEIGHTS_FILE}: normaliser widths {normalizer.dims} do not "
                                  f"fit the score net (obs {net.config.obs_dim}, action {net.config.cond_dim})")
        r = meta["report"]
        report = FitReport(heldout=[HeldoutRow(**row) for row in r["heldout"]], label_sigma=r["label_sigma"],
                           chosen_by=r["chosen_by"], train_rows=r["train_rows"], valid_rows=r["valid_rows"],
                           final_loss=r["final_loss"])
        return cls(net, normalizer, config, report)

    def with_sigma(self, sigma: float) -> SpatialAttentionEstimator:
        """The same model read at another σ (for diagnostics; SA at different σ do not mix)."""
        return SpatialAttentionEstimator(self.net, self.normalizer, self.config,
                                         replace(self.report, label_sigma=float(sigma), chosen_by="override"))


def choose_sigma(rows: list[HeldoutRow], config: EstimatorConfig) -> tuple[float, str]:
    """The read-out σ and how it was chosen: ``config.label_sigma`` if set, else the smallest σ of
    ``rows`` whose held-out gain clears ``min_gain`` and two standard errors.

    A σ at the lower edge of the training range (``sigma_min``) is passed over while any other
    qualifies: the network only ever saw noise levels on one side of it, and there every analytic
    case of ``benchmarks/attention_analytic.py`` over-read SA 1.3–2.4× (8 fits), while the same σ
    read 0.75–1.0× of the truth when the range went lower (``sigma_min`` 0.01).
    """
    if config.label_sigma is not None:
        return float(config.label_sigma), "config"
    ordered = sorted(rows, key=lambda r: (r.sigma <= config.sigma_min, r.sigma))
    for row in ordered:
        if row.gain > max(config.min_gain, 2.0 * row.gain_stderr):
            return row.sigma, "held-out gain"
    best = max(rows, key=lambda r: r.gain)
    return best.sigma, "fallback: largest gain (no σ helped)"


def check_pairs(obs: np.ndarray, actions: np.ndarray, obs_dim: int | None = None,
                action_dim: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    obs, actions = np.asarray(obs, dtype=np.float64), np.asarray(actions, dtype=np.float64)
    if obs.ndim != 2 or actions.ndim != 2 or len(obs) != len(actions):
        raise ValueError(f"obs and actions must be (N, D_o) and (N, D_a) with the same N, got {obs.shape} and {actions.shape}")
    for name, arr, want in (("obs", obs, obs_dim), ("actions", actions, action_dim)):
        if want is not None and arr.shape[1] != want:
            raise ValueError(f"{name} has {arr.shape[1]} columns; the estimator was fitted on {want}")
        if not np.all(np.isfinite(arr)):
            row = int(np.argwhere(~np.isfinite(arr))[0, 0])
            raise ValueError(f"{name} has a non-finite value in row {row}")
    return obs, actions


class torch_threads:
    """Run a block with ``torch.set_num_threads(n)``, restoring the previous count."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> None:
        self.prev = torch.get_num_threads()
        torch.set_num_threads(self.n)

    def __exit__(self, *exc: object) -> None:
        torch.set_num_threads(self.prev)
