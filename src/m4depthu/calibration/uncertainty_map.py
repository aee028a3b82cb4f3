"""Post-hoc calibration of the uncertainty: a strictly increasing map of the evaluated uncertainty.

The map acts on the uncertainty the paper evaluates, u (Δz for U_rho, σ_z in metres for U_z):
``u' = u * m(u)`` with ``log m`` piecewise linear in ``log u`` between knots and constant beyond
them, and ``u * m(u)`` strictly increasing, so the ranking of the pixels, and with it every AuSE,
is unchanged. Every uncertainty output of the network is multiplied by the same per-pixel factor
m(u), which keeps the outputs consistent with one another (the relative parallax uncertainty r
and Δz are proportional per pixel) and scales the error model's sigma by m
(m4depthu.calibration.error_model). A single scale factor is the map with one knot.

The map is stored in checkpoints as a plain dict (``to_dict``; loads under ``weights_only=True``)
and applied by ``M4DepthU.step`` to its outputs (not to the temporal state, which keeps what the
network was trained with), hence by eval.py, the Predictor, predict.py and the ONNX export.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from m4depthu.uncertainty_mode import UncertaintyMode

#: The outputs multiplied by the calibration factor.
UNCERTAINTY_OUTPUT_KEYS: tuple[str, ...] = (
    "rel_uncertainty_depth",
    "rel_uncertainty_para",
    "uncertainty_depth",
    "uncertainty_para",
)
CALIBRATION_METHODS: tuple[str, ...] = ("scale", "monotone")
_TINY = 1e-12


class CalibrationError(ValueError):
    """A stored or requested calibration is not usable (the message names the key at fault)."""


class UncertaintyCalibration(nn.Module):
    """``u -> u * m(u)`` for the evaluated uncertainty u of a network of ``uncertainty_mode``.

    Args:
        uncertainty_mode: the network's mode (the map is refused on a network of the other one).
        log_u_knots: (K,) strictly increasing knots in log u (K >= 1).
        log_factors: (K,) log m at the knots; ``log u + log m`` must be strictly increasing.
        method: "scale" (K = 1) or "monotone".
        info: what it was fitted on (split, pixels, coverage before/after), stored with it.
    """

    def __init__(
        self,
        uncertainty_mode: str,
        log_u_knots: Sequence[float],
        log_factors: Sequence[float],
        method: str = "scale",
        info: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.mode = UncertaintyMode.parse(uncertainty_mode)
        if method not in CALIBRATION_METHODS:
            raise CalibrationError(f"calibration method={method!r}; expected one of {list(CALIBRATION_METHODS)}")
        knots = [float(x) for x in log_u_knots]
        factors = [float(y) for y in log_factors]
        if not knots or len(knots) != len(factors):
            raise CalibrationError(
                f"log_u_knots ({len(knots)}) and log_factors ({len(factors)}) need the same length >= 1"
            )
        if not all(math.isfinite(v) for v in knots + factors):
            raise CalibrationError("log_u_knots and log_factors must be finite")
        if any(b <= a for a, b in zip(knots, knots[1:])):
            raise CalibrationError("log_u_knots must be strictly increasing")
        mapped = [x + y for x, y in zip(knots, factors)]
        if any(b <= a for a, b in zip(mapped, mapped[1:])):
            raise CalibrationError(
                "the calibrated uncertainty must increase with the raw one (log u + log m strictly increasing)"
            )
        self.method = method
        self._knots, self._factors = knots, factors
        self.info = dict(info or {})

    @classmethod
    def single_scale(
        cls, uncertainty_mode: str, factor: float, info: Mapping[str, Any] | None = None
    ) -> "UncertaintyCalibration":
        if not (math.isfinite(factor) and factor > 0):
            raise CalibrationError(f"a calibration scale factor must be finite and > 0, got {factor}")
        return cls(uncertainty_mode, [0.0], [math.log(factor)], "scale", info)

    def factor(self, u: torch.Tensor) -> torch.Tensor:
        """m(u), same shape as ``u``. Elementwise operations only (exports to ONNX)."""
        x = torch.log(u.clamp(min=_TINY))
        knots, values = self._knots, self._factors  # Python floats: constants in a traced graph
        log_m = torch.zeros_like(x) + values[0]
        for k in range(len(knots) - 1):
            width = knots[k + 1] - knots[k]
            slope = (values[k + 1] - values[k]) / width
            log_m = log_m + slope * torch.clamp(x - knots[k], min=0.0, max=width)
        return torch.exp(log_m)

    def forward(self, outputs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The outputs with every uncertainty multiplied by m(u) (``accuracy_depth`` recomputed)."""
        u = outputs[self.mode.evaluated_key]
        m = self.factor(u).to(u.dtype)
        out = dict(outputs)
        for key in UNCERTAINTY_OUTPUT_KEYS:
            if key in out:
                out[key] = out[key] * m
        if "accuracy_depth" in out:
            accuracy = 1.0 / (1.0 + out["rel_uncertainty_depth"])
            if "rel_uncertainty_para" in out:  # the reference's marker of an unset uncertainty
                accuracy = accuracy - (out["rel_uncertainty_para"] == 0).to(accuracy.dtype)
            out["accuracy_depth"] = accuracy
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain types only (safe for ``torch.load(weights_only=True)``)."""
        return {
            "uncertainty_mode": self.mode.value,
            "method": self.method,
            "log_u_knots": list(self._knots),
            "log_factors": list(self._factors),
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, stored: Mapping[str, Any]) -> "UncertaintyCalibration":
        if not isinstance(stored, Mapping):
            raise CalibrationError(f"uncertainty_calibration must be a table, got {type(stored).__name__}")
        missing = [k for k in ("uncertainty_mode", "log_u_knots", "log_factors") if k not in stored]
        if missing:
            raise CalibrationError(f"uncertainty_calibration lacks {missing}")
        try:
            return cls(
                stored["uncertainty_mode"],
                stored["log_u_knots"],
                stored["log_factors"],
                stored.get("method", "monotone"),
                stored.get("info"),
            )
        except (TypeError, ValueError) as error:
            raise CalibrationError(f"uncertainty_calibration: {error}") from error

    def extra_repr(self) -> str:
        return f"mode={self.mode.value}, method={self.method}, knots={len(self._knots)}"
