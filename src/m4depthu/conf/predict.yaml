# python predict.py input=<folder of images> poses=<file> pose_format=tum|kitti|matrices \
#     intrinsics=[fx,fy,cx,cy] ckpt_path=<checkpoint> [output_dir=...] [video=true]
# See docs/predict.md for the pose convention, the output files and their scales.

input: ???            # folder of images (.png/.jpg/...), processed in name order as ONE trajectory
poses: ???            # pose file, one world-from-camera pose per image, same order
pose_format: tum      # tum | kitti | matrices
camera_axes: opencv   # camera axes of the pose file: opencv (x right, y down, z fwd) | opengl | ned
intrinsics: ???       # [fx, fy, cx, cy] in pixels of the input images (pixel centres at +0.5)
ckpt_path: ???        # m4depthu checkpoint (training checkpoint or save_network / converted TF weights)
input_size: null      # [H, W] fed to the network (multiples of 2^levels); null = checkpoint's, else 384x384
device: auto          # auto (cuda if available, else cpu) | cpu | cuda | cuda:1 ... (as eval.py)
cpu_threads: auto     # auto (adapted to the load, frame by frame) | N (fixed) | torch (torch's default); docs/performance.md
precision: float32    # float32 (exact) | bf16 (refiners in bfloat16: ~2x faster on AMX CPUs) | int8 (CPU; the first 8 frames run in float32 and calibrate) | fp16 (CUDA) | auto (bf16 where the CPU has bf16 units, else int8 on x86 with AVX2, else float32; recorded); docs/performance.md
output_interpolation: nearest  # network size -> image size: nearest | bilinear
output_dir: ${hydra:runtime.output_dir}
overwrite: false      # true: delete predict.py's previous outputs in output_dir first (else a non-empty output_dir is refused)
min_translation: 0.001  # metres since the last estimated frame; below it a frame gets no estimate (no parallax: depth unobservable)
interval_coverage: 0.9  # nominal coverage of depth_lower/ depth_upper/ (the error model's central interval; docs/predict.md)

image_extensions: [.png, .jpg, .jpeg, .bmp, .tif, .tiff, .webp]
save_npy: true        # depth/ uncertainty/ rel_uncertainty/ depth_lower/ depth_upper/ <stem>.npy float32
save_interval: true   # depth_lower/ depth_upper/: the interval holding the depth with probability interval_coverage
save_png: true        # the same as 16-bit PNG (scales in docs/predict.md)
save_preview: true    # preview/<stem>.png: image | log depth | log relative uncertainty
preview_height: 384   # preview panel height in pixels; null = image height
depth_range: null     # [near, far] metres of the depth colour map; null = per-frame 2-98 percentiles
uncertainty_range: null  # [low, high] of the relative-uncertainty colour map; null = per frame
video: false          # also write preview.mp4 (OpenCV mp4v) of the previews
video_fps: 10

hydra:
  job:
    name: predict  # the job log is predict.log whichever entry point runs it
    chdir: false
  help:  # only predict.py's own options (the shared conf/ also holds train.py's groups)
    app_name: predict.py
    template: |-
      predict.py (console script m4depthu-predict): depth and uncertainty of your own image sequence
      with known camera poses, frame by frame. docs/predict.md

      == Options ==
      input=<folder>               images, taken in file-name order as one trajectory (required)
      poses=<file>                 one world-from-camera pose per image (required)
      pose_format=tum|kitti|matrices  camera_axes=opencv|opengl|ned
      intrinsics=[fx,fy,cx,cy]     pixels of the input images (required)
      ckpt_path=<file>             m4depthu checkpoint (required)
      output_dir=<folder>          overwrite=true to replace predict.py's previous outputs there
      input_size=[H,W]  device=auto|cpu|cuda  precision=float32|bf16|int8|fp16|auto  min_translation=<m>
      cpu_threads=auto|N|torch     CPU threads (auto: adapted to the load, docs/performance.md)
      interval_coverage=0.9        coverage of the depth interval written to depth_lower/ depth_upper/
      save_npy / save_png / save_preview / video=true|false

      == Config (every key can be overridden: key=value) ==
      $CONFIG
      Hydra's own options: predict.py --hydra-help
  run:
    dir: outputs/predict/${now:%Y-%m-%d}/${now:%H-%M-%S}
