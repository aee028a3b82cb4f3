"""Depth and uncertainty on your own image sequence with known camera poses.

    python predict.py input=frames/ poses=traj.txt pose_format=tum intrinsics=[fx,fy,cx,cy] \
        ckpt_path=m4depthu.ckpt [output_dir=out/] [video=true] [overwrite=true]

The work is done by ``m4depthu.inference.run``; options: conf/predict.yaml; outputs, formats and
scales: docs/predict.md.
"""

import sys

import hydra
from omegaconf import DictConfig
from omegaconf.errors import MissingMandatoryValue

import m4depthu.config_resolvers  # noqa: F401 - resolvers used by conf/hydra
from m4depthu.errors import UserError, exit_with_user_error, hydra_run_dir
from m4depthu.inference.run import run


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    try:
        run(cfg)
    except MissingMandatoryValue as error:
        exit_with_user_error("predict.py", f"missing required argument {error.full_key}=... (see conf/predict.yaml or docs/predict.md)",
                             hydra_run_dir())
    except UserError as error:
        exit_with_user_error("predict.py", error, hydra_run_dir())
    except KeyboardInterrupt:
        print("predict.py: interrupted (each output file is written atomically: none is left half-written)", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
