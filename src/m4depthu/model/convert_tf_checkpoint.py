"""Convert an official TensorFlow M4Depth+U checkpoint into an m4depthu checkpoint.

    pip install "m4depthu[tensorflow]"
    python -m m4depthu.model.convert_tf_checkpoint path/to/ckpt_dir out.ckpt [--uncertainty-mode relative]

``path/to/ckpt_dir`` holds ``checkpoint`` and the ``.index`` / ``.data-*`` files (or give the
checkpoint prefix). Only this command needs TensorFlow.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from m4depthu.uncertainty_mode import UNCERTAINTY_MODES
from m4depthu.model.checkpoint import save_network
from m4depthu.model.network import M4DepthU
from m4depthu.model.reference_weights import load_reference_weights


def read_tensorflow_variables(checkpoint: str | Path) -> dict[str, np.ndarray]:
    """{object-graph key: array} of the model variables (no optimizer slots, no counters)."""
    try:
        import tensorflow as tf  # noqa: PLC0415 - optional dependency
    except ImportError as error:
        raise SystemExit('converting needs TensorFlow: pip install "m4depthu[tensorflow]"') from error
    checkpoint = Path(checkpoint)
    prefix = tf.train.latest_checkpoint(str(checkpoint)) if checkpoint.is_dir() else str(checkpoint)
    if prefix is None:
        raise SystemExit(f"no TensorFlow checkpoint found in {checkpoint} (expected a 'checkpoint' file and .index/.data files)")
    reader = tf.train.load_checkpoint(prefix)
    # Parameters only: optimizer slots, step counters and the inference memory buffers are dropped.
    keys = [
        k for k in reader.get_variable_to_shape_map()
        if k.split("/")[0] in ("encoder", "d_estimator") and ".OPTIMIZER_SLOT" not in k and ("conv_layers" in k or "dn_layers" in k)
    ]
    return {k: reader.get_tensor(k) for k in keys}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", help="TensorFlow checkpoint directory or prefix")
    parser.add_argument("output", help="m4depthu checkpoint to write (.ckpt)")
    parser.add_argument("--uncertainty-mode", default="relative", choices=list(UNCERTAINTY_MODES))
    parser.add_argument("--levels", type=int, default=6)
    parser.add_argument("--uncertainty-head-layers", type=int, default=0, help="internal value (reference CLI value - 1)")
    args = parser.parse_args(argv)
    net = M4DepthU(levels=args.levels, uncertainty_mode=args.uncertainty_mode, uncertainty_head_layers=args.uncertainty_head_layers)
    load_reference_weights(net, read_tensorflow_variables(args.checkpoint))
    save_network(net, args.output, extra={"converted_from": str(args.checkpoint)})
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
