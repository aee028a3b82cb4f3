"""Train M4Depth+U.   python train.py [loss=urho|uz] [data=synthetic|midair|...] [experiment=...]

See README.md; the configuration lives in conf/ (conf/train.yaml is the entry point).
"""

import sys

import hydra
from omegaconf import DictConfig

from m4depthu.errors import UserError, exit_with_user_error, hydra_run_dir
from m4depthu.training.module import TrainingDiverged
from m4depthu.training.run import fit_and_test


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Returns the best value of the monitored validation metric (callbacks.model_checkpoint.monitor,
    lower is better): what Hydra's sweepers (Optuna, Nevergrad, Ax) minimise."""
    try:
        return fit_and_test(cfg).best_score
    except UserError as error:
        exit_with_user_error("train.py", error, hydra_run_dir())
    except TrainingDiverged as error:
        print(f"train.py: error: {error}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        print("train.py: interrupted (checkpoints and result files are written atomically: none is left half-written; "
              "resume with ckpt_path=auto)", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
