"""The two uncertainty strategies of M4Depth+U, with what each one means downstream.

``UncertaintyMode`` is a ``StrEnum``: a member equals its string (``"relative"``,
``"probabilistic"``), so configs and checkpoints keep storing plain strings and load with
``torch.load(..., weights_only=True)``. Code never branches on a mode: it asks the member's
``representation`` (m4depthu.uncertainty_representation, one class per mode) for what differs —
the decoder's uncertainty outputs, the parallax/depth uncertainty conversions, the error model,
the evaluated key, unit and label.

Where the mode comes from: a loss class names the mode it trains (``uncertainty_mode``); train.py
builds the network in its loss's mode (``loss=urho|uz``), and ``check_pairing`` refuses a loss
and a network of different modes put together in Python.
"""

from __future__ import annotations

import enum
import functools
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from m4depthu.uncertainty_representation import UncertaintyRepresentation


class UncertaintyMode(enum.StrEnum):
    """``RELATIVE`` = M4Depth+U_rho (the paper's method, loss L_rho: Laplace on the parallax, the
    network outputs a relative parallax uncertainty Δρ); ``PROBABILISTIC`` = M4Depth+U_z (the
    baseline, loss L_z: Laplace on the linear depth, the network outputs σ_ζ → σ_z in metres)."""

    RELATIVE = "relative"
    PROBABILISTIC = "probabilistic"

    @classmethod
    def parse(cls, value: str | UncertaintyMode) -> UncertaintyMode:
        """The member named by ``value``; a ValueError listing the choices otherwise."""
        if type(value) is cls:  # already a member (the decoder's calls, every level of every frame)
            return value
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"uncertainty_mode={value!r}; expected one of {[m.value for m in cls]}") from None

    @property
    def representation(self) -> UncertaintyRepresentation:
        """The behaviour of this mode (m4depthu.uncertainty_representation)."""
        return _representations()[self]

    @property
    def evaluated_key(self) -> str:
        """The network output the paper evaluates (and the temporal recurrence carries):
        Δz (unitless) for relative networks, σ_z (metres) for probabilistic ones."""
        return self.representation.evaluated_key

    @property
    def unit(self) -> str:
        """Axis label of the evaluated uncertainty."""
        return self.representation.unit

    @property
    def method_label(self) -> str:
        """Table I name of a network trained in this mode."""
        return self.representation.method_label


@functools.cache
def _representations() -> dict[UncertaintyMode, UncertaintyRepresentation]:
    """m4depthu.uncertainty_representation's table, imported on first use: it needs torch and the
    geometry, which themselves name the modes."""
    from m4depthu.uncertainty_representation import REPRESENTATIONS

    return REPRESENTATIONS


#: The choices, as strings (argument parsers, error messages).
UNCERTAINTY_MODES: tuple[str, ...] = tuple(m.value for m in UncertaintyMode)


def check_pairing(loss_mode: str, network_mode: str, loss_name: str = "the loss") -> UncertaintyMode:
    """The one check that a loss trains the mode its network was built in (a Python user's
    pairing, or a ``+model.net.uncertainty_mode=`` added on train.py's command line: the training
    config has no such key, the network takes its loss's mode).

    Raises:
        ValueError: naming both modes and how to choose the mode.
    """
    loss, network = UncertaintyMode.parse(loss_mode), UncertaintyMode.parse(network_mode)
    if loss is not network:
        raise ValueError(
            f"{loss_name} trains the {loss.value!r} uncertainty mode "
            f"but the network is built in {network.value!r} mode: "
            f"build the network with uncertainty_mode={loss.value!r} (train.py: the loss alone chooses the mode, "
            "loss=urho for 'relative' or loss=uz for 'probabilistic'; drop any model.net.uncertainty_mode)"
        )
    return loss
