"""Starting a training run from the network weights of an existing checkpoint (fine-tuning).

``model.init_weights=<file>`` takes the network weights of any m4depthu checkpoint (a training
checkpoint, a ``save_network`` file, converted TF weights) into the run's freshly built network;
the optimizer, the schedule and the step count start anew (``ckpt_path`` still means resume). The
two networks must be the same: a checkpoint of the other uncertainty mode or of other architecture
keys is refused in one line naming what differs. Keys that only act at initialisation or on the
training gradient (:data:`TRAINING_ONLY_KEYS`) may differ. A post-hoc uncertainty calibration
stored in the checkpoint is not carried over: fine-tuning changes the uncertainty it was fitted to.
"""

from __future__ import annotations

from pathlib import Path

from m4depthu.model.checkpoint import (
    STATE_PREFIX,
    CheckpointError,
    check_finite,
    network_config_from_checkpoint,
    read_checkpoint,
)
from m4depthu.model.network import M4DepthU

#: Network keys that do not change what the weights mean (initialisation, training gradients).
TRAINING_ONLY_KEYS: frozenset[str] = frozenset({"straight_through_log_clip", "zero_init_heads"})


def load_initial_weights(net: M4DepthU, path: str | Path) -> M4DepthU:
    """Copy the network weights of checkpoint ``path`` into ``net`` (in place; returns ``net``).

    Raises:
        CheckpointError: the file is missing, unreadable or not an m4depthu checkpoint; its weights
            hold NaN/inf; or its network differs from ``net``'s (naming the keys and both values).
    """
    path = Path(path).expanduser()
    where = f"model.init_weights={str(path)!r}"
    try:
        checkpoint = read_checkpoint(path)
        check_finite(checkpoint, path)
        stored = network_config_from_checkpoint(checkpoint).to_dict()
    except CheckpointError as error:
        raise CheckpointError(f"{where}: {error}") from None
    wanted = net.config.to_dict()
    differ = [key for key in wanted if key not in TRAINING_ONLY_KEYS and stored.get(key) != wanted[key]]
    if differ:
        details = ", ".join(f"{key} {stored.get(key)!r} (this run: {wanted[key]!r})" for key in differ)
        hint = (
            " (loss=urho trains the relative mode, loss=uz the probabilistic one)"
            if "uncertainty_mode" in differ
            else ""
        )
        raise CheckpointError(f"{where}: its network differs from this run's in {details}{hint}")
    state = {k[len(STATE_PREFIX) :]: v for k, v in checkpoint["state_dict"].items() if k.startswith(STATE_PREFIX)}
    missing, unexpected = net.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{where}: its weights do not fit the network (missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    return net
