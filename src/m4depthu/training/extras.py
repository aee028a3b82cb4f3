"""``cfg.extras`` (conf/extras/default.yaml), the train entry point's utilities as
lightning-hydra-template users know them: ``extras.print_config``, ``extras.ignore_warnings`` and
``extras.enforce_tags``. All are off by default, so that a plain run prints what it always did."""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence

from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, ListConfig, OmegaConf

from m4depthu.errors import UserError

#: The tree's first branches, in this order; the other top-level keys follow in theirs.
FIRST = ("data", "model", "loss", "callbacks", "logger", "trainer", "paths", "extras")


def apply_extras(cfg: DictConfig) -> None:
    """Honour ``cfg.extras`` before anything is created: refuse a run without tags
    (``enforce_tags``, a :class:`UserError`), silence warnings (``ignore_warnings``), print the
    configuration tree (``print_config``)."""
    extras = cfg.get("extras") or {}
    if extras.get("enforce_tags") and not cfg.get("tags"):
        raise UserError(
            "this run has no tags and extras.enforce_tags=true: give some, e.g. tags=[beta_sweep], "
            "or set extras.enforce_tags=false"
        )
    if extras.get("ignore_warnings"):
        warnings.filterwarnings("ignore")
        os.environ["PYTHONWARNINGS"] = "ignore"  # the DDP and loader worker processes too
    if extras.get("print_config"):
        print_config_tree(cfg)


@rank_zero_only
def print_config_tree(cfg: DictConfig, first: Sequence[str] = FIRST, resolve: bool = True) -> None:
    """The configuration as a rich tree: one branch per top-level key, its YAML inside."""
    from rich import print as rich_print
    from rich.syntax import Syntax
    from rich.tree import Tree

    tree = Tree("CONFIG", style="dim", guide_style="dim")
    keys = [k for k in first if k in cfg] + [k for k in cfg if k not in first]
    for key in keys:
        branch = tree.add(str(key), style="bold", guide_style="dim")
        value = cfg[key]
        text = (
            OmegaConf.to_yaml(value, resolve=resolve) if isinstance(value, (DictConfig, ListConfig)) else f"{value}\n"
        )
        branch.add(Syntax(text or "{}\n", "yaml", theme="ansi_dark", background_color="default"))
    rich_print(tree)
