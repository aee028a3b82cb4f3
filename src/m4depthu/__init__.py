"""m4depthu: M4Depth+U in PyTorch Lightning + Hydra.

Importing any part of the package registers the OmegaConf resolvers that conf/ uses (train.yaml's
defaults list needs them), so composing the configuration from Python works after any m4depthu import.
"""

import m4depthu.config_resolvers  # noqa: F401
