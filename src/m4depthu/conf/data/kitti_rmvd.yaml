# Robust MVD benchmark on KITTI (paper Table II): the benchmark's 93 key frames, test only.
# Each key frame is estimated causally: the network streams the context_frames frames before it in
# its drive, context_stride apart (memory reset at the first), then the key frame, which alone is
# scored: Eigen metrics and the benchmark's own (RMVD_AbsRel, RMVD_Inliers103, RMVD_AuSE), plus
# metrics.md's Table II with the time per frame. Full-size frames (370x1226 on these drives) are
# fitted to image_size by `fit` (pad: bottom/right, intrinsics unchanged; crop: bottom-centre
# window, principal point shifted); never resized. See docs/evaluation.md "Robust MVD benchmark".
# The keys not written here are _base/dataset.yaml's defaults.
defaults:
  - _base/dataset@_here_
  - _self_

_target_: m4depthu.data.kitti_rmvd_datamodule.KittiRMVDDataModule
kind: kitti_rmvd
root: ${paths.kitti_root}
# The key-frame CSVs (one per key frame), written from the KITTI root on first use when the folder
# holds none (generate_split), or by: python -m m4depthu.data.kitti_rmvd_splits --root ... --out ...
test_split: ${paths.kitti_rmvd_splits}/context${data.context_frames}_stride${data.context_stride}
generate_split: true
# Default: 3 frames at stride 2 (key-6, key-4, key-2, key), the 4-frame stride-2 sequences of the
# reference's KITTI CSVs, which its kitti-raw-rmvd evaluation also scored on their 4th frame only.
context_frames: 3
context_stride: 2
fit: pad                # pad | crop
image_size: [384, 1280] # multiple of 2^levels (64): pad 370x1226 -> 384x1280; crop e.g. [320, 1216]
db_seq_len: 4
batch_size: 1
num_workers: 2
augment: false
split_hint: "generate the key-frame CSVs with: python -m m4depthu.data.kitti_rmvd_splits --root ${paths.kitti_root} --out ${data.test_split} (needs the 4 KITTI raw drives with oxts/ and calibration, and the annotated depth maps)"
