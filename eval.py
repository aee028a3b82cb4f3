"""Evaluate checkpoints.   python eval.py ckpt_path=<ckpt> [data=midair|kitti|tartanair_winter|...]
                                      [compare_ckpt_path=<ckpt>] [device=auto|cpu|cuda] [max_frames=N]

The same as the console script ``m4depthu-eval`` (m4depthu/cli.py); see docs/evaluation.md, the
configuration is conf/eval.yaml.
"""

from m4depthu.cli import eval_main

if __name__ == "__main__":
    eval_main()
