# Your own recording(s) in the TUM RGB-D layout (rgb.txt, depth.txt, groundtruth.txt, rgb/, depth/):
# TUM RGB-D, ETH3D SLAM, Bonn RGB-D and many recording tools write it; other recordings convert with
# python -m m4depthu.data.to_tum_layout. docs/data.md, "Your own recording".
#   python eval.py data=tum_rgbd data.root=<rec> data.intrinsics=[fx,fy,cx,cy] ckpt_path=<ckpt>
#   python train.py experiment=finetune data.root=<rec> data.intrinsics=[...] model.init_weights=<ckpt>
# The keys not written here are _base/dataset.yaml's defaults.
defaults:
  - _base/dataset@_here_
  - _self_

kind: tum_rgbd
root: ${oc.env:M4DEPTHU_RECORDING_ROOT,???}  # one recording, or a folder whose sub-folders are recordings
intrinsics: ???         # [fx, fy, cx, cy] in pixels of the stored images, as predict.py takes them
depth_scale: 5000.0     # depth PNG units per metre (TUM: 5000; a PNG in millimetres: 1000); .npy depth is metres
camera_axes: opencv     # the trajectory's camera axes: opencv | opengl | ned (as predict.py's camera_axes)
max_difference: 0.02    # seconds between a colour image and its depth map (TUM's associate.py)
max_pose_delay: 0.05    # seconds: a frame's pose is interpolated between two poses both this close
# The parts of each recording, contiguous in time: the first 70 % train, the next 10 % validate,
# the last 20 % test ([0, 0, 1]: test on the whole recording). With several recordings,
# train_recordings / val_recordings / test_recordings name them instead (lists of folder names).
split_fractions: [0.7, 0.1, 0.2]
train_recordings: null
val_recordings: null
test_recordings: null
train_split: train
val_split: val
test_split: test
# Frame spacing: the network sees usable parallax only between frames far enough apart. min_baseline
# keeps a frame whose camera centre is that many metres from the last kept one; frame_stride (when
# set) keeps every N-th frame instead. train_offsets > 1 starts the rule again at each of the first N
# frames of the training part (N interleaved training trajectories). The checkpoint records them,
# and predict.py and the ROS node follow them (min_baseline=auto).
frame_stride: null
min_baseline: 0.0
train_offsets: 1
image_size: [128, 192]  # frames of any size are centre-cropped to this aspect ratio, then resized
db_seq_len: 4           # a training window is drawn from 4-frame chunks
num_workers: 0
frame_cache_mb: 256
schedule: finetune
