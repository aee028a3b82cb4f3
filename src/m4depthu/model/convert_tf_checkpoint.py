"""Convert an official TensorFlow M4Depth+U checkpoint into an m4depthu checkpoint.

    pip install "m4depthu[tensorflow]"
    python -m m4depthu.model.convert_tf_checkpoint tf_ckpt_path=path/to/ckpt_dir out=out.ckpt \
        [uncertainty_mode=relative]
    python -m m4depthu.model.convert_tf_checkpoint path/to/ckpt_dir out.ckpt [--uncertainty-mode relative]

(console script ``m4depthu-convert-tf``). ``path/to/ckpt_dir`` holds ``checkpoint`` and the
``.index`` / ``.data-*`` files (or give the checkpoint prefix). Only this command needs TensorFlow.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from m4depthu.errors import USER_ERROR_STATUS, UserError
from m4depthu.key_value_args import KeyValueArgumentParser
from m4depthu.model.checkpoint import save_network
from m4depthu.model.network import M4DepthU
from m4depthu.model.reference_weights import load_reference_weights
from m4depthu.optional_extras import require_extra
from m4depthu.uncertainty_mode import UNCERTAINTY_MODES


def read_tensorflow_variables(checkpoint: str | Path) -> dict[str, np.ndarray]:
    """{object-graph key: array} of the model variables (no optimizer slots, no counters).

    Raises:
        UserError: TensorFlow is not installed (the message names the extra), or no checkpoint in ``checkpoint``.
    """
    tf = require_extra("tensorflow", "tensorflow", "converting a TensorFlow checkpoint")
    checkpoint = Path(checkpoint)
    prefix = tf.train.latest_checkpoint(str(checkpoint)) if checkpoint.is_dir() else str(checkpoint)
    if prefix is None:
        raise UserError(
            f"no TensorFlow checkpoint found in {checkpoint} (expected a 'checkpoint' file and .index/.data files)"
        )
    reader = tf.train.load_checkpoint(prefix)
    # Parameters only: optimizer slots, step counters and the inference memory buffers are dropped.
    keys = [
        k
        for k in reader.get_variable_to_shape_map()
        if k.split("/")[0] in ("encoder", "d_estimator")
        and ".OPTIMIZER_SLOT" not in k
        and ("conv_layers" in k or "dn_layers" in k)
    ]
    return {k: reader.get_tensor(k) for k in keys}


def main(argv: list[str] | None = None) -> int:
    """``m4depthu-convert-tf``: returns 0, or 2 after one error line (a user error: bad argument,
    no checkpoint there, weights that do not fit, missing ``tensorflow`` extra)."""
    parser = KeyValueArgumentParser(
        prog="m4depthu-convert-tf",
        usage="%(prog)s tf_ckpt_path=<tf_ckpt_dir> out=<converted.ckpt> [uncertainty_mode=relative] [levels=6] "
        "[uncertainty_head_layers=0]\n"
        "       %(prog)s <tf_ckpt_dir> <converted.ckpt> [--uncertainty-mode relative] "
        "[--levels 6] [--uncertainty-head-layers 0]",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("checkpoint", key="tf_ckpt_path", help="TensorFlow checkpoint directory or prefix")
    parser.add_argument("output", key="out", help="m4depthu checkpoint to write (.ckpt)")
    parser.add_argument(
        "--uncertainty-mode", key="uncertainty_mode", default="relative", choices=list(UNCERTAINTY_MODES)
    )
    parser.add_argument("--levels", key="levels", type=int, default=6)
    parser.add_argument(
        "--uncertainty-head-layers",
        key="uncertainty_head_layers",
        type=int,
        default=0,
        help="internal value (reference CLI value - 1)",
    )
    args = parser.parse_args(argv)
    try:
        variables = read_tensorflow_variables(args.checkpoint)
        net = M4DepthU(
            levels=args.levels,
            uncertainty_mode=args.uncertainty_mode,
            uncertainty_head_layers=args.uncertainty_head_layers,
        )
        load_reference_weights(net, variables)
        save_network(net, args.output, extra={"converted_from": str(args.checkpoint)})
    except (UserError, OSError) as error:
        print(f"{parser.prog}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return USER_ERROR_STATUS
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
