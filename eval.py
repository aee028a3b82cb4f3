"""Evaluate checkpoints.   python eval.py ckpt_path=<ckpt> [data=midair|kitti|tartanair_winter|...]
                                      [compare_ckpt_path=<ckpt>] [device=auto|cpu|cuda] [max_frames=N]

See docs/evaluation.md; the configuration is conf/eval.yaml.
"""

import sys

import hydra
from omegaconf import DictConfig

import m4depthu.config_resolvers  # noqa: F401 - resolvers used by conf/hydra (sweep folders)
from m4depthu.errors import UserError, exit_with_user_error, hydra_run_dir
from m4depthu.evaluation.run import evaluate


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    try:
        evaluate(cfg)
    except UserError as error:
        # A user-side problem (checkpoint, dataset, option, a corrupt data file): the message says it all.
        exit_with_user_error("eval.py", error, hydra_run_dir())
    except KeyboardInterrupt:
        print("eval.py: interrupted (result files are written atomically: none is left half-written)", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
