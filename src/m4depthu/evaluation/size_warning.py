"""eval.py's warning about a checkpoint evaluated at a size it was not meant for.

The paper trains on Mid-Air at 384x384 and tests zero-shot at each set's own resolution (KITTI
256x768, TartanAir 384x512: the loaders' ``default_size``). So evaluating at the training size or
at the test set's protocol size is the intended use; any other size gets one warning line that says
which sizes would be.
"""

from __future__ import annotations

from pathlib import Path


def size_warning(
    ckpt_path: str | Path,
    trained_size: tuple[int, int] | None,
    size: tuple[int, int],
    protocol_size: tuple[int, int] | None,
    kind: str,
) -> str | None:
    """The warning line for evaluating ``ckpt_path`` at ``size``, or None when there is nothing to say.

    Args:
        ckpt_path: the checkpoint (named in the message).
        trained_size: (H, W) stored in the checkpoint as its training size; None = unknown (no warning).
        size: (H, W) the test split is streamed at (``data.image_size``).
        protocol_size: (H, W) of the test set's evaluation protocol (the loader's ``default_size``);
            None = the set has none.
        kind: the dataset kind (named in the message).
    """
    if trained_size is None:
        return None
    trained, evaluated = tuple(trained_size), tuple(size)
    protocol = None if protocol_size is None else tuple(protocol_size)
    if evaluated in (trained, protocol):
        return None
    message = (
        f"warning: {ckpt_path} was trained at {list(trained)} but is evaluated at data.image_size={list(evaluated)}"
    )
    hint = f"pass data.image_size={list(trained)} to evaluate it as trained"
    if protocol is None:
        return f"{message}; {hint}"
    if protocol != trained:
        hint += f" or data.image_size={list(protocol)} for the {kind} protocol"
    return f"{message}, neither its training size nor the {kind} protocol's {list(protocol)}; {hint}"
