"""Depth and uncertainty on your own image sequence with known camera poses.

    python predict.py input=frames/ poses=traj.txt pose_format=tum intrinsics=[fx,fy,cx,cy] \
        ckpt_path=m4depthu.ckpt [output_dir=out/] [video=true] [overwrite=true]

The same as the console script ``m4depthu-predict`` (m4depthu/cli.py; the work is done by
``m4depthu.inference.run``); options: conf/predict.yaml; outputs, formats and scales: docs/predict.md.
"""

from m4depthu.cli import predict_main

if __name__ == "__main__":
    predict_main()
