"""Per-dimension min–max normalisation to ``[-1, 1]``, one set of statistics per named field.

Why min–max (not mean/std): diffusion and consistency policies sample in a box (``[-1, 1]``
after clipping), and the Spatial Attention scores are read in the same normalised units, so
every consumer must agree on one affine map per dimension. The statistics travel with the
weights as flat tensors (``"action.min"``, ``"action.max"``; safetensors-friendly) and loading
them into a normaliser that expects other fields or widths fails loudly (DESIGN.md, style 8).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TypeVar

import numpy as np
import torch

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)

_SUFFIXES = ("min", "max")


class MinMaxNormalizer:
    """Maps field ``key``'s dimension ``d`` from ``[lo_d, hi_d]`` to ``[-1, 1]``.

    ``lo``/``hi`` are the *effective* bounds: the data range, widened to ``min_range`` around
    its centre for near-constant dimensions (see ``fit``). Storing effective bounds keeps the
    map fully described by the state dict, with no hidden floor parameter.
    """

    def __init__(self, stats: Mapping[str, tuple[torch.Tensor, torch.Tensor]] | None = None) -> None:
        self._stats: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        for key, (lo, hi) in (stats or {}).items():
            self._stats[key] = _check_bounds(key, torch.as_tensor(lo), torch.as_tensor(hi))

    # ------------------------------------------------------------------ construction

    @classmethod
    def fit(
        cls,
        data: Mapping[str, np.ndarray | torch.Tensor],
        min_range: float | Mapping[str, float | np.ndarray] = 1e-4,
    ) -> MinMaxNormalizer:
        """Fit bounds on ``data[key]`` of shape ``(N, D)`` (all frames of the training split).

        ``min_range`` is a floor on each dimension's range in physical units (a scalar, or per
        key a scalar or ``(D,)`` array). A dimension whose range is below it — a gripper that
        never moves, a cube that never tilts — gets bounds ``centre ± min_range / 2`` instead
        of its tiny data range, so sensor noise is not blown up to the whole ``[-1, 1]`` box.
        """
        stats: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        for key, values in data.items():
            x = np.asarray(values.detach().cpu() if isinstance(values, torch.Tensor) else values, dtype=np.float64)
            if x.ndim != 2 or x.shape[0] == 0:
                raise ValueError(f"fit data {key!r} must have shape (N >= 1, D), got {x.shape}")
            if not np.all(np.isfinite(x)):
                bad = np.argwhere(~np.isfinite(x))[0]
                raise ValueError(f"fit data {key!r} has a non-finite value at row {bad[0]}, dim {bad[1]}")
            floor = min_range.get(key, 1e-4) if isinstance(min_range, Mapping) else min_range
            floor = np.broadcast_to(np.asarray(floor, dtype=np.float64), (x.shape[1],))
            if np.any(floor <= 0):
                raise ValueError(f"min_range for {key!r} must be positive, got {floor}")
            lo, hi = x.min(axis=0), x.max(axis=0)
            centre = 0.5 * (lo + hi)
            narrow = (hi - lo) < floor
            lo = np.where(narrow, centre - 0.5 * floor, lo)
            hi = np.where(narrow, centre + 0.5 * floor, hi)
            stats[key] = (torch.from_numpy(lo.copy()), torch.from_numpy(hi.copy()))
        return cls(stats)

    @classmethod
    def from_state_dict(cls, state: Mapping[str, torch.Tensor]) -> MinMaxNormalizer:
        """Rebuild from ``state_dict()`` output; every field needs both ``.min`` and ``.max``."""
        fields: dict[str, dict[str, torch.Tensor]] = {}
        for name, tensor in state.items():
            key, dot, suffix = name.rpartition(".")
            if not dot or suffix not in _SUFFIXES or not key:
                raise KeyError(f"normaliser state key {name!r} is not of the form '<field>.min' or '<field>.max'")
            fields.setdefault(key, {})[suffix] = torch.as_tensor(tensor)
        stats = {}
        for key, parts in fields.items():
            missing = [s for s in _SUFFIXES if s not in parts]
            if missing:
                raise KeyError(f"normaliser state for field {key!r} lacks {', '.join(f'{key}.{m}' for m in missing)}")
            stats[key] = (parts["min"], parts["max"])
        return cls(stats)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Flat ``{"<field>.min": (D,), "<field>.max": (D,)}`` float64 tensors, contiguous."""
        out: dict[str, torch.Tensor] = {}
        for key, (lo, hi) in self._stats.items():
            out[f"{key}.min"] = lo.clone().contiguous()
            out[f"{key}.max"] = hi.clone().contiguous()
        return out

    def load_state_dict(self, state: Mapping[str, torch.Tensor]) -> None:
        """Replace the statistics, requiring exactly the same fields and widths as now.

        Why strict: a checkpoint whose normaliser has other fields or widths than the model
        expects would otherwise run with silently wrong inputs.
        """
        other = MinMaxNormalizer.from_state_dict(state)
        if set(other.keys) != set(self.keys):
            raise KeyError(
                "normaliser fields differ: expected "
                f"{sorted(self.keys)}, got {sorted(other.keys)} "
                f"(missing {sorted(set(self.keys) - set(other.keys))}, "
                f"unexpected {sorted(set(other.keys) - set(self.keys))})"
            )
        for key in self.keys:
            mine, theirs = self._stats[key][0].shape, other._stats[key][0].shape
            if mine != theirs:
                raise ValueError(
                    f"normaliser field {key!r}: expected {key}.min/max of shape {tuple(mine)}, got {tuple(theirs)}"
                )
        self._stats = other._stats

    # ------------------------------------------------------------------ use

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self._stats)

    @property
    def dims(self) -> dict[str, int]:
        return {key: int(lo.shape[0]) for key, (lo, _) in self._stats.items()}

    def __contains__(self, key: object) -> bool:
        return key in self._stats

    def bounds(self, key: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Effective ``(lo, hi)`` bounds, each ``(D,)``."""
        return self._get(key)

    def normalize(self, key: str, x: ArrayT) -> ArrayT:
        """``(..., D)`` physical -> ``(..., D)`` in ``[-1, 1]`` on the fit data; same type as ``x``."""
        lo, hi = self._cast(key, x)
        return (x - lo) / (hi - lo) * 2.0 - 1.0

    def unnormalize(self, key: str, x: ArrayT) -> ArrayT:
        """``(..., D)`` normalised -> ``(..., D)`` physical; inverse of ``normalize``."""
        lo, hi = self._cast(key, x)
        return (x + 1.0) * 0.5 * (hi - lo) + lo

    def __repr__(self) -> str:
        return f"MinMaxNormalizer({', '.join(f'{k}: {d}' for k, d in self.dims.items())})"

    def _get(self, key: str) -> tuple[torch.Tensor, torch.Tensor]:
        try:
            return self._stats[key]
        except KeyError:
            raise KeyError(f"normaliser has no field {key!r}; fields: {', '.join(self._stats) or '(none)'}") from None

    def _cast(self, key: str, x: np.ndarray | torch.Tensor):
        lo, hi = self._get(key)
        if x.shape[-1:] != lo.shape:
            raise ValueError(f"normaliser field {key!r} expects shape (..., {lo.shape[0]}), got {tuple(x.shape)}")
        if isinstance(x, torch.Tensor):
            dtype = x.dtype if x.is_floating_point() else torch.float32
            return lo.to(x.device, dtype), hi.to(x.device, dtype)
        dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
        return lo.numpy().astype(dtype), hi.numpy().astype(dtype)


def _check_bounds(key: str, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if lo.ndim != 1 or lo.shape != hi.shape:
        raise ValueError(
            f"normaliser field {key!r}: {key}.min and {key}.max must be 1-D of equal shape, "
            f"got {tuple(lo.shape)} and {tuple(hi.shape)}"
        )
    lo, hi = lo.detach().to(torch.float64).cpu(), hi.detach().to(torch.float64).cpu()
    if not bool(torch.all(hi > lo)):
        d = int(torch.nonzero(~(hi > lo))[0, 0])
        raise ValueError(
            f"normaliser field {key!r}: max must exceed min in every dim; dim {d} has min {lo[d]} >= max {hi[d]}"
        )
    return lo, hi
