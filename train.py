"""Train M4Depth+U.   python train.py [loss=urho|uz] [data=synthetic|midair|...] [experiment=...]

See README.md; the configuration lives in conf/ (conf/train.yaml is the entry point).
"""

import hydra
from omegaconf import DictConfig

from m4depthu.training.run import train


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    train(cfg)


if __name__ == "__main__":
    main()
