"""The two uncertainty strategies of M4Depth+U, with what each one means downstream.

``UncertaintyMode`` is a ``StrEnum``: a member equals its string (``"relative"``,
``"probabilistic"``), so configs and checkpoints keep storing plain strings and load with
``torch.load(..., weights_only=True)``; code asks the member for its keys, units and labels
instead of comparing strings.
"""

from __future__ import annotations

import enum


class UncertaintyMode(enum.StrEnum):
    """``RELATIVE`` = M4Depth+U_rho (the paper's method, loss L_rho: Laplace on the parallax, the
    network outputs a relative parallax uncertainty Δρ); ``PROBABILISTIC`` = M4Depth+U_z (the
    baseline, loss L_z: Laplace on the linear depth, the network outputs σ_ζ → σ_z in metres)."""

    RELATIVE = "relative"
    PROBABILISTIC = "probabilistic"

    @classmethod
    def parse(cls, value: str | UncertaintyMode) -> UncertaintyMode:
        """The member named by ``value``; a ValueError listing the choices otherwise."""
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"uncertainty_mode={value!r}; expected one of {[m.value for m in cls]}") from None

    @property
    def evaluated_key(self) -> str:
        """The network output the paper evaluates (and the temporal recurrence carries):
        Δz (unitless) for relative networks, σ_z (metres) for probabilistic ones."""
        return "rel_uncertainty_depth" if self is UncertaintyMode.RELATIVE else "uncertainty_depth"

    @property
    def unit(self) -> str:
        """Axis label of the evaluated uncertainty."""
        return "Δz, relative [–]" if self is UncertaintyMode.RELATIVE else "σ_z [m]"

    @property
    def method_label(self) -> str:
        """Table I name of a network trained in this mode."""
        return "M4Depth+U_rho" if self is UncertaintyMode.RELATIVE else "M4Depth+U_z"


#: The choices, as strings (argument parsers, error messages).
UNCERTAINTY_MODES: tuple[str, ...] = tuple(m.value for m in UncertaintyMode)


def check_pairing(loss_mode: str, network_mode: str, loss_name: str = "the loss") -> UncertaintyMode:
    """The one check that a loss trains the mode its network was built in.

    Raises:
        ValueError: naming both modes and the setting to change.
    """
    loss, network = UncertaintyMode.parse(loss_mode), UncertaintyMode.parse(network_mode)
    if loss is not network:
        raise ValueError(
            f"{loss_name} trains the {loss.value!r} uncertainty mode but the network is built in {network.value!r} mode "
            "(set model.net.uncertainty_mode, or pick the loss with loss=urho|uz)"
        )
    return loss
