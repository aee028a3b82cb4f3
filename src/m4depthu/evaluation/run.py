"""``evaluate(cfg)``: what ``python eval.py`` does, callable from tests with a composed config.

One or two checkpoints are rebuilt from their stored network configuration and stream the data
module's test split frame by frame (T = 1, B = 1, temporal state reset on ``new_traj``) into one
:class:`EvaluationProtocol` each — the same code as the validation/test of training. Results are
written into ``cfg.paths.output_dir`` (docs/evaluation.md lists the files), each file atomically.

The pieces: ``evaluation.models`` (checkpoints, data, errors), ``evaluation.streaming`` (the frame
loop), ``evaluation.results`` (one writer per result file).
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from m4depthu.cpu_threads import DEFAULT_CPU_THREADS, threads_for_device
from m4depthu.evaluation.calibrate import calibrate_models
from m4depthu.evaluation.constant_baseline import (
    constant_depth_baseline,
    constant_label,
    stream_depths,
    wants_constant_baseline,
)
from m4depthu.evaluation.loggers import log_evaluation
from m4depthu.evaluation.models import (  # noqa: F401 - the public names of eval.py's pipeline
    METHOD_LABELS,
    CapturedSample,
    EvaluatedModel,
    EvaluationError,
    _hydra_choice,
    build_test_dataset,
    evaluation_rules,
    load_models,
    method_labels,
    resolve_device,
    trajectory_key,
)
from m4depthu.evaluation.results import per_trajectory_rows, write_results  # noqa: F401
from m4depthu.evaluation.size_warning import size_warning
from m4depthu.evaluation.streaming import sample_targets, stream  # noqa: F401
from m4depthu.evaluation.table_ii import append_table_ii, device_name, ms_per_frame, table_ii_markdown
from m4depthu.metrics.tables import plain_metrics, print_table
from m4depthu.result_files import write_text as write_text_atomic
from m4depthu.training.config_checks import ConfigError, check_data_options


def evaluate(cfg: DictConfig) -> dict[str, dict[str, float]]:
    """Evaluate ``cfg.ckpt_path`` (and ``cfg.compare_ckpt_path``) on ``cfg.data``'s test split.

    Returns:
        ``{method label: {metric: value}}`` (the rows of metrics.md).

    Raises:
        EvaluationError: missing/invalid checkpoint, missing dataset, invalid option.
    """
    max_frames = cfg.get("max_frames")
    if max_frames is not None and (not isinstance(max_frames, int) or max_frames < 1):
        raise EvaluationError(f"max_frames must be a positive integer or null, got {max_frames!r}")
    try:
        wants_constant_baseline(cfg.get("constant_baseline", "auto"), 0)
    except ValueError as error:
        raise EvaluationError(str(error)) from error
    device = resolve_device(str(cfg.get("device", "auto")))
    try:
        governor = threads_for_device(cfg.get("cpu_threads", DEFAULT_CPU_THREADS), device)
    except ValueError as error:
        raise EvaluationError(str(error)) from error
    metrics_device = resolve_device(str(cfg.metrics_device)) if cfg.get("metrics_device") else None
    if metrics_device == device:
        metrics_device = None
    # The rules of data.kind's frame source (dataset_name, when set, overrides them).
    rules = evaluation_rules(cfg)
    dataset_name = str(cfg.get("dataset_name") or cfg.data.get("kind"))
    try:
        check_data_options(cfg.data)
    except ConfigError as error:
        raise EvaluationError(str(error)) from error
    models = load_models(cfg, device, rules, metrics_device)
    output_dir = Path(cfg.paths.output_dir)
    # The test size is checked before a calibration (which takes minutes and writes checkpoints).
    datamodule = build_test_dataset(cfg.data)
    dataset = datamodule.test_dataset
    height, width = dataset.source.size
    for model in models:
        multiple = 2**model.net.config.levels
        if height % multiple or width % multiple:
            raise EvaluationError(
                f"data.image_size={[height, width]} is not a multiple of 2^levels = {multiple} "
                f"required by the network of {model.ckpt_path}"
            )
    if cfg.get("calibrate"):
        models = calibrate_models(models, cfg, device, rules, output_dir, metrics_device)
    benchmark = getattr(
        dataset.source, "configure_protocol", None
    )  # a benchmark's frames and metrics (data=kitti_rmvd)
    if benchmark is not None:
        for model in models:
            benchmark(model.protocol)
    # The first model's frames are the governor's units (one kind of work: a compared model may
    # cost more or less per frame); the thread count it picks applies to every model.
    models[0].stream.governor = governor
    for model in models:
        # the training size and the test set's protocol size (the loader's default) are both intended
        warning = size_warning(
            model.ckpt_path, model.trained_size, (height, width), dataset.source.default_size, dataset.source.kind
        )
        if warning is not None:
            print(warning)
    loader = datamodule.test_dataloader()
    num_frames = len(dataset) if max_frames is None else min(len(dataset), max_frames)
    set_name = _hydra_choice("data") or dataset_name
    title = f"{set_name} — {cfg.data.get('test_split')}"
    print(
        f"evaluating {', '.join(f'{m.label} ({m.ckpt_path})' for m in models)} on {title}: "
        f"{num_frames} of {len(dataset)} frames, {height}x{width}, device {device}"
    )

    streamed, samples = stream(
        models,
        loader,
        num_frames,
        device,
        int(cfg.get("num_samples") or 0),
        bool(cfg.get("progress", True)),
        metrics_device,
    )
    results = {m.label: plain_metrics(m.protocol.compute()) for m in models}
    table = dict(results)
    constant = None
    # not for a benchmark, whose own frame selection (configure_protocol) the rules do not hold
    if benchmark is None and wants_constant_baseline(cfg.get("constant_baseline", "auto"), num_frames):
        constant = constant_depth_baseline(stream_depths(dataset, num_frames), rules)
        if constant.get("AbsRel") is not None:
            table[constant_label(constant["depth_m"])] = {k: v for k, v in constant.items() if k != "depth_m"}
    meta = {
        "data": set_name,
        "protocol_rules": "kitti" if models[0].protocol.kitti_like else "dense",
        "dataset_kind": cfg.data.get("kind"),
        "test_split": str(cfg.data.get("test_split")),
        "image_size": [height, width],
        "frames_streamed": streamed,
        "frames_in_split": len(dataset),
        "device": str(device),
        "constant_depth_baseline": constant,
    }
    if benchmark is not None:
        meta["ms_per_frame"] = {m.label: ms_per_frame(m.step_seconds) for m in models}
        meta["timing_device"] = device_name(device)
    print_table(table, title=f"Evaluation on {title}")
    write_text_atomic(output_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    written = write_results(
        output_dir,
        models,
        table,
        meta,
        samples,
        bool(cfg.get("per_frame_metrics", True)),
        bool(cfg.get("plots", True)),
        title,
    )
    if benchmark is not None:
        append_table_ii(
            output_dir / "metrics.md",
            table_ii_markdown(
                results,
                meta["ms_per_frame"],
                meta["timing_device"],
                (height, width),
                dataset.source.frames_per_sequence,
            ),
        )
    loggers = log_evaluation(cfg, results, written)
    print(
        f"results: {output_dir} ({len(written) + 1} files)"
        + (f"; also logged to {', '.join(type(x).__name__ for x in loggers)}" if loggers else "")
    )
    return results
