"""Train M4Depth+U.   python train.py [loss=urho|uz] [data=synthetic|midair|...] [experiment=...]

The same as the console script ``m4depthu-train`` (m4depthu/cli.py); the configuration lives in
conf/ (conf/train.yaml is the entry point). See README.md.
"""

from m4depthu.cli import train_main

if __name__ == "__main__":
    train_main()
