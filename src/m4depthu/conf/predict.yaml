# python predict.py input=<folder of images | video file> poses=<file> pose_format=tum|euroc|csv|kitti|matrices \
#     intrinsics=[fx,fy,cx,cy] ckpt_path=<checkpoint> [output_dir=...] [video=true]
# See docs/predict.md for the pose convention, the output files and their scales.

input: ???            # folder of images (.png/.jpg/...), processed in name order as ONE trajectory; or a video file (OpenCV VideoCapture)
poses: ???            # pose file: timestamped (tum, euroc, csv: associated with the frames by time) or one pose per frame in order (kitti, matrices)
pose_format: tum      # tum | euroc | csv | kitti | matrices
camera_axes: opencv   # camera axes of the poses' camera frame: opencv (x right, y down, z fwd) | opengl | ned
image_timestamps: auto  # frame stamps: auto (a video's container stamps; a folder's names when they are stamps) | none (one pose per frame, in order) | names | container | <file> (one per frame)
image_timestamps_unit: auto  # s | ms | us | ns of a timestamps file or of the names; auto: ns when every stamp is an integer >= 1e15, else s
pose_columns: {t: timestamp, x: x, y: y, z: z, qx: qx, qy: qy, qz: qz, qw: qw}  # pose_format=csv: header name of each field
pose_time_unit: s     # pose_format=csv: unit of its time column (s | ms | us | ns); tum is in s, euroc in ns
camera_from_body: null  # the poses are of a body (IMU): T_cam_body, X_cam = T @ X_body, as a 4x4 or [tx,ty,tz,qx,qy,qz,qw]
body_from_camera: null  # or its inverse T_body_cam (EuRoC's cam0/sensor.yaml T_BS); set at most one of the two
time_offset: 0.0      # seconds added to the pose stamps to get camera-clock stamps (t_cam = t_pose + time_offset)
max_pose_delay: 0.05  # seconds: the poses a frame is interpolated from must both lie this close to its stamp
min_baseline: auto    # metres the camera moves between estimated frames; auto: the spacing the checkpoint was trained with where it records one, else 1.25 when associated by time (docs/predict.md), else 0 (every frame)
frame_stride: null    # N: estimate every N-th frame with a pose instead of min_baseline
intrinsics: ???       # [fx, fy, cx, cy] in pixels of the input images (pixel centres at +0.5); cx in [0, W], cy in [0, H]
intrinsics_scale_with_size: false  # frames of different sizes: false = refused; true = one camera, intrinsics (of the first frame) scaled to each frame's size
ckpt_path: ???        # m4depthu checkpoint (training checkpoint or save_network / converted TF weights)
input_size: null      # [H, W] fed to the network (multiples of 2^levels); null = checkpoint's, else 384x384
device: auto          # auto (cuda if available, else cpu) | cpu | cuda | cuda:1 ... (as eval.py)
cpu_threads: auto     # auto (adapted to the load, frame by frame) | N (fixed) | torch (torch's default); docs/performance.md
precision: float32    # float32 (exact) | bf16 (refiners in bfloat16: faster on CPUs with AMX or AVX512-BF16) | int8 (CPU; the first 8 frames run in float32 and calibrate) | fp16 (CUDA) | auto (bf16 where the CPU has bf16 units, else int8 on x86 with AVX2, else float32; recorded); docs/performance.md
output_interpolation: nearest  # network size -> image size: nearest | bilinear
output_dir: null      # null: outputs/predict/<date>/<time>; Hydra's .hydra/ and predict.log go there too (hydra.run.dir)
overwrite: false      # true: replace the files predict.py wrote there (listed in its predict_manifest.json), once the new ones are done; else a non-empty output_dir is refused
min_translation: auto  # metres since the last estimated frame; below it a frame gets no estimate (no parallax: depth unobservable); auto: the spacing the checkpoint was trained with where it records one, else 0.001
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
  callbacks:  # a user error removes only what this run created in its run folder (m4depthu/run_folders.py)
    run_folder:
      _target_: m4depthu.run_folders.RecordRunFolder
  help:  # only predict.py's own options (the shared conf/ also holds train.py's groups)
    app_name: predict.py
    template: |-
      predict.py (console script m4depthu-predict): depth and uncertainty of your own image sequence
      with known camera poses, frame by frame. docs/predict.md

      == Options ==
      input=<folder>|<video>       images in file-name order, or a video file: one trajectory (required)
      poses=<file>                 world-from-camera (or body, with camera_from_body) poses (required)
      pose_format=tum|euroc|csv|kitti|matrices  camera_axes=opencv|opengl|ned
      image_timestamps=auto|none|names|container|<file>  image_timestamps_unit=auto|s|ns  time_offset=<s>
      camera_from_body=<4x4 or [tx,ty,tz,qx,qy,qz,qw]>  max_pose_delay=<s>  pose_columns={t: ..., x: ...}
      min_baseline=auto|<m>  frame_stride=N  which frames are estimated (keyframes)
      intrinsics=[fx,fy,cx,cy]     pixels of the input images (required)
      intrinsics_scale_with_size=true  frames of several sizes from one camera (else refused)
      ckpt_path=<file>             m4depthu checkpoint (required)
      output_dir=<folder>          overwrite=true to replace the files predict.py wrote there before
      input_size=[H,W]  device=auto|cpu|cuda  precision=float32|bf16|int8|fp16|auto  min_translation=auto|<m>
      cpu_threads=auto|N|torch     CPU threads (auto: adapted to the load, docs/performance.md)
      interval_coverage=0.9        coverage of the depth interval written to depth_lower/ depth_upper/
      save_npy / save_png / save_preview / video=true|false

      == Config (every key can be overridden: key=value) ==
      $CONFIG
      Hydra's own options: predict.py --hydra-help
  run:  # the output folder itself: no other folder is created
    dir: ${m4depthu_or:${output_dir},outputs/predict/${now:%Y-%m-%d}/${now:%H-%M-%S}}
