"""The console scripts: ``m4depthu-train``, ``m4depthu-eval``, ``m4depthu-predict`` (and the
repository's ``train.py``, ``eval.py``, ``predict.py``, which call these).

The configuration is the package's ``m4depthu/conf`` (the repository's top-level ``conf/`` links
to it), so an installed wheel works from any folder: ``m4depthu-train --cfg job``,
``m4depthu-train loss=uz data=midair paths.midair_root=/data/midair``. Every script follows
``m4depthu.errors``: a user error is one line and exit status 2. The two argparse scripts,
``m4depthu-export-onnx`` and ``m4depthu-convert-tf``, take the same ``key=value`` tokens
(``m4depthu.key_value_args``) and follow the same rule.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig
from omegaconf.errors import MissingMandatoryValue

import m4depthu.config_resolvers  # noqa: F401 - resolvers used by conf/hydra (sweep folders)
from m4depthu.errors import USER_ERROR_STATUS, UserError, disk_full_error, exit_with_user_error, hydra_run_dir

CONFIG_PATH = "pkg://m4depthu.conf"


def exit_if_disk_full(script: str, error: OSError) -> None:
    """A full disk met outside m4depthu's own writers (a logger's files): one line, exit status 2."""
    if error.errno is not None:
        full = disk_full_error(error, error.filename or hydra_run_dir() or ".")
        if full is not None:
            exit_with_user_error(script, full, hydra_run_dir())


def missing_key_message(error: MissingMandatoryValue) -> str:
    """One line for a required key left unset (``???``), e.g. data=tum_rgbd's data.root or data.intrinsics."""
    key = error.full_key
    where = "docs/data.md, 'Your own recording'" if str(key).startswith("data.") else "docs/configuration.md"
    return f"missing required argument {key}=... ({where})"


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="train")
def train_main(cfg: DictConfig) -> float | None:
    """Train (conf/train.yaml). Returns the best monitored validation score to Hydra's sweepers."""
    from m4depthu.training.module import TrainingDiverged
    from m4depthu.training.run import fit_and_test

    try:
        return fit_and_test(cfg).best_score
    except MissingMandatoryValue as error:
        exit_with_user_error("train.py", missing_key_message(error), hydra_run_dir())
    except UserError as error:
        exit_with_user_error("train.py", error, hydra_run_dir())
    except TrainingDiverged as error:
        # The run folder keeps what the run wrote (its checkpoints, if any, are named in the message).
        print(f"train.py: error: {error}", file=sys.stderr)
        sys.exit(USER_ERROR_STATUS)
    except OSError as error:
        exit_if_disk_full("train.py", error)
        raise
    except KeyboardInterrupt:
        print(
            "train.py: interrupted (checkpoints and result files are written atomically: none is left half-written; "
            "resume with ckpt_path=auto)",
            file=sys.stderr,
        )
        sys.exit(130)
    return None


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="eval")
def eval_main(cfg: DictConfig) -> None:
    """Evaluate checkpoints (conf/eval.yaml)."""
    from m4depthu.evaluation.run import evaluate

    try:
        evaluate(cfg)
    except MissingMandatoryValue as error:
        exit_with_user_error("eval.py", missing_key_message(error), hydra_run_dir())
    except UserError as error:
        exit_with_user_error("eval.py", error, hydra_run_dir())
    except OSError as error:
        exit_if_disk_full("eval.py", error)
        raise
    except KeyboardInterrupt:
        print("eval.py: interrupted (result files are written atomically: none is left half-written)", file=sys.stderr)
        sys.exit(130)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="predict")
def predict_main(cfg: DictConfig) -> None:
    """Depth and uncertainty of an image sequence with known poses (conf/predict.yaml)."""
    from m4depthu.inference.run import run

    try:
        run(cfg)
    except MissingMandatoryValue as error:
        exit_with_user_error(
            "predict.py",
            f"missing required argument {error.full_key}=... (see conf/predict.yaml or docs/predict.md)",
            hydra_run_dir(),
        )
    except UserError as error:
        exit_with_user_error("predict.py", error, hydra_run_dir())
    except OSError as error:
        exit_if_disk_full("predict.py", error)
        raise
    except KeyboardInterrupt:
        print(
            "predict.py: interrupted (output_dir holds no partial results: the outputs are moved there only once every "
            "frame is done)",
            file=sys.stderr,
        )
        sys.exit(130)
