"""The LightningModule: a thin shell around the network, the loss and the evaluation protocol.

Data flows one way: batch of sequences -> ``net`` (training mode) -> ``loss`` -> logs; for
validation and test the same network streams frame after frame (``net.step``) into an
``EvaluationProtocol`` whose torchmetrics states are reduced across DDP ranks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import lightning as L
import torch

from m4depthu.evaluation.protocol import EvaluationProtocol
from m4depthu.loggers import log_pictures
from m4depthu.losses.multilevel import MultiLevelLoss
from m4depthu.model.checkpoint import checkpoint_metadata
from m4depthu.model.initial_weights import load_initial_weights
from m4depthu.model.network import M4DepthU
from m4depthu.model.stream import DepthStream
from m4depthu.training.global_batch import lr_factor
from m4depthu.training.pictures import training_pictures
from m4depthu.uncertainty_mode import check_pairing


def frame_spacing(source_options: dict[str, Any] | None) -> dict[str, Any] | None:
    """The frame spacing of a training set that has one (``data.min_baseline`` / ``data.frame_stride``
    of a recording), as stored in checkpoints (:func:`~m4depthu.model.checkpoint.trained_frame_spacing`)."""
    if not source_options or "min_baseline" not in source_options:
        return None
    stride = source_options.get("frame_stride")
    return {
        "min_baseline": float(source_options["min_baseline"]),
        "frame_stride": None if stride is None else int(stride),
    }


class TrainingDiverged(RuntimeError):
    """Too many consecutive training steps had a non-finite loss or gradient."""


class M4DepthULitModule(L.LightningModule):
    """Trains and evaluates an ``M4DepthU``.

    Args:
        net: the network, or a partial ``M4DepthU`` without ``uncertainty_mode`` (conf/model's),
            which is built here in the loss's mode.
        loss: the training strategy (``RelativeParallaxLoss`` = U_rho or ``ProbabilisticDepthLoss``
            = U_z); its ``uncertainty_mode`` must be the network's (``check_pairing``).
        optimizer: a partial optimizer taking the parameters (``torch.optim.Adam`` with the
            reference's Keras Adam, lr 1e-4, eps 1e-7 in conf/model/optimizer/keras_adam.yaml).
        scheduler: a partial learning-rate scheduler taking the optimizer, stepped after every
            optimizer step (a skipped non-finite step counts too); None = constant.
        max_consecutive_skipped_steps: stop with ``TrainingDiverged`` after this many
            consecutive non-finite steps (loss or gradients); 0 = never stop. A skipped step
            leaves the weights and the optimizer state untouched but counts toward
            ``trainer.max_steps``, so a diverged run still ends and keeps writing checkpoints.
        val_dataset_name, test_dataset_name: the dataset kinds (``data.val_kind``, ``data.kind``)
            whose registered frame sources give the evaluation rules
            (:meth:`EvaluationProtocol.for_source`: KITTI's 4th-frame rule for sparse sources,
            dense rules otherwise); validation defaults to the test's.
        picture_every_n_steps: log gt/estimate pictures every N optimizer steps (0 = never).
        val_ause_stride: validation feeds the AuSE every N-th frame: 4 as the test when validation
            streams whole trajectories; 1 for 4-frame validation windows (``data.val_seq_len=4``),
            where a stride of 4 would pick only the skipped first frames.
        test_random_ause: the test also reports ``RandomAuSE_*``, the AuSE of the same predictions
            ordered by a random uncertainty (the level an uninformative uncertainty reaches).
        run_config: the resolved run configuration (plain dict), stored in checkpoints.
        gradient_clip_val, gradient_clip_algorithm: clip the gradients of each real step to this
            norm (``"norm"``, the default) or value (``"value"``) with Lightning's
            ``clip_gradients``, after the non-finite check; None or 0 = no clipping. train.py takes
            them from ``trainer.gradient_clip_val`` / ``trainer.gradient_clip_algorithm``.
        accumulate_grad_batches: sum the gradients of N batches (each loss divided by N) into one
            optimizer step; the non-finite check and the skip rule apply to the accumulated step,
            and ``trainer.max_steps`` counts optimizer steps. From ``trainer.accumulate_grad_batches``.
        lr_scaling, lr_reference_batch_size, global_batch_size: ``"linear"`` or ``"sqrt"`` scale
            the optimizer's learning rate by (``global_batch_size / lr_reference_batch_size``) or
            its square root; ``"none"`` (default) leaves it. ``global_batch_size`` is the samples
            per optimizer step over every device (train.py resolves it, training/global_batch.py).
        init_weights: a checkpoint whose network weights the run starts from (fine-tuning:
            :func:`~m4depthu.model.initial_weights.load_initial_weights`; its network must be this
            one); the optimizer and schedule start anew. None = the network's initialisation.
    """

    def __init__(
        self,
        net: M4DepthU | Callable[..., M4DepthU],
        loss: MultiLevelLoss,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[[torch.optim.Optimizer], torch.optim.lr_scheduler.LRScheduler] | None = None,
        val_dataset_name: str | None = None,
        test_dataset_name: str = "midair",
        picture_every_n_steps: int = 500,
        val_ause_stride: int = 4,
        test_random_ause: bool = False,
        max_consecutive_skipped_steps: int = 100,
        run_config: dict[str, Any] | None = None,
        gradient_clip_val: float | None = None,
        gradient_clip_algorithm: str | None = None,
        accumulate_grad_batches: int = 1,
        lr_scaling: str = "none",
        lr_reference_batch_size: int = 3,
        global_batch_size: int | None = None,
        init_weights: str | None = None,
    ) -> None:
        super().__init__()
        if max_consecutive_skipped_steps < 0:
            raise ValueError(f"max_consecutive_skipped_steps must be >= 0, got {max_consecutive_skipped_steps}")
        if gradient_clip_val is not None and gradient_clip_val < 0:
            raise ValueError(f"gradient_clip_val must be >= 0, got {gradient_clip_val}")
        if gradient_clip_algorithm is not None and gradient_clip_algorithm.lower() not in ("norm", "value"):
            raise ValueError(f"gradient_clip_algorithm must be norm or value, got {gradient_clip_algorithm!r}")
        if int(accumulate_grad_batches) < 1:
            raise ValueError(f"accumulate_grad_batches must be >= 1, got {accumulate_grad_batches}")
        if lr_scaling != "none" and global_batch_size is None:
            raise ValueError(f"lr_scaling={lr_scaling!r} needs the global batch (global_batch_size)")
        self.gradient_clip_val = gradient_clip_val or None
        self.gradient_clip_algorithm = (gradient_clip_algorithm or "norm").lower()
        self.accumulate_grad_batches = int(accumulate_grad_batches)
        self.lr_factor = (
            lr_factor(lr_scaling, global_batch_size, lr_reference_batch_size) if lr_scaling != "none" else 1.0
        )
        self.global_batch_size = global_batch_size
        self._accumulated = 0  # batches whose gradients are summed since the last optimizer step
        self._accumulated_loss_finite = True
        self._stepping = False  # an optimizer.step() of finite gradients is in progress (clip them)
        if not isinstance(net, torch.nn.Module):  # a partial network: built in its loss's mode, unless told another
            net = net(**{"uncertainty_mode": loss.uncertainty_mode, **getattr(net, "keywords", {})})
        check_pairing(loss.uncertainty_mode, net.uncertainty_mode, f"loss {type(loss).__name__}")
        if init_weights:  # fine-tuning: the weights of a checkpoint, a fresh optimizer and schedule
            load_initial_weights(net, init_weights)
        self.init_weights = str(init_weights) if init_weights else None
        self.net = net
        self.loss = loss
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.picture_every_n_steps = picture_every_n_steps
        self.run_config = run_config
        self.run_record: dict[str, Any] | None = None  # what ran (training.run_record), set at fit start
        mode = net.uncertainty_mode
        self.val_protocol = EvaluationProtocol.for_source(
            val_dataset_name or test_dataset_name, ause_stride=val_ause_stride, uncertainty_mode=mode
        )
        self.test_protocol = EvaluationProtocol.for_source(
            test_dataset_name, random_ause=test_random_ause, uncertainty_mode=mode
        )
        self.automatic_optimization = False  # manual steps: a non-finite step is skipped on every rank
        self.max_consecutive_skipped_steps = int(max_consecutive_skipped_steps)
        self.register_buffer("skipped_steps", torch.zeros((), dtype=torch.long))
        self.register_buffer("consecutive_skipped_steps", torch.zeros((), dtype=torch.long))
        self._depth_stream = DepthStream(self.net)

    # ----------------------------------------------------------------------------------- training
    def forward(self, batch: dict[str, torch.Tensor]) -> list[list[dict[str, torch.Tensor]]]:
        return self.net(
            batch["image"],
            batch["rotation"],
            batch["translation"],
            batch["focal"],
            batch["principal"],
            batch["new_traj"],
        )

    def _gradients_finite(self) -> bool:
        grads = [p.grad for p in self.net.parameters() if p.grad is not None]
        if not grads:
            return False
        return bool(torch.stack([torch.isfinite(g).all() for g in grads]).all())

    def _skip_step(self, optimizer: Any) -> None:
        """Count a step that changes nothing: weights, optimizer state and moments stay as they are.

        ``optimizer.step()`` (Lightning's, so that global_step, max_steps and the schedule advance)
        with every gradient set to None: torch optimizers and KerasAdam leave a parameter without a
        gradient untouched. A mixed-precision GradScaler asserts on a step without gradients, so it
        gets one infinite gradient instead: it then skips the step and lowers its scale, as it does
        for an overflow.
        """
        optimizer.zero_grad(set_to_none=True)
        scaler = getattr(self.trainer.precision_plugin, "scaler", None)
        if scaler is not None:
            first = next(p for group in optimizer.param_groups for p in group["params"])
            first.grad = torch.full_like(first, float("inf"))
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    def on_before_optimizer_step(self, optimizer: torch.optim.Optimizer) -> None:
        # Gradients are unscaled here under mixed precision; skipped steps are not clipped.
        if self._stepping and self.gradient_clip_val:
            self.clip_gradients(
                optimizer,
                gradient_clip_val=self.gradient_clip_val,
                gradient_clip_algorithm=self.gradient_clip_algorithm,
            )

    def on_validation_model_zero_grad(self) -> None:
        # A validation between two accumulated batches must not drop the gradients summed so far.
        if self._accumulated == 0:
            super().on_validation_model_zero_grad()

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        optimizer = self.optimizers()
        accumulate = self.accumulate_grad_batches
        completes_step = self._accumulated + 1 >= accumulate  # this batch ends an optimizer step
        outputs = self(batch)
        losses = self.loss(outputs, batch)
        if self._accumulated == 0:
            optimizer.zero_grad(set_to_none=True)
        # Backward even on a non-finite loss so that DDP's gradient all-reduce stays in step. The
        # losses of accumulated batches are divided by N (the step's loss is their mean), and only
        # the last one's backward all-reduces the summed gradients across DDP ranks.
        if accumulate > 1:
            with optimizer.toggle_model(sync_grad=completes_step):
                self.manual_backward(losses["loss"] / accumulate)
        else:
            self.manual_backward(losses["loss"])
        self._accumulated_loss_finite = self._accumulated_loss_finite and bool(torch.isfinite(losses["loss"]))
        self._accumulated += 1
        finite = True
        if completes_step:
            finite = self._accumulated_loss_finite and self._gradients_finite()
            finite = self.trainer.strategy.reduce_boolean_decision(finite, all=True)
            self._accumulated, self._accumulated_loss_finite = 0, True
            if finite:
                self.consecutive_skipped_steps.zero_()
                self._stepping = True
                try:
                    optimizer.step()
                finally:
                    self._stepping = False
            else:
                # Nothing reaches the weights or the optimizer state, but the step is counted:
                # global_step, the schedule and max_steps advance as for a real step.
                self.skipped_steps += 1
                self.consecutive_skipped_steps += 1
                self._skip_step(optimizer)
            if self.scheduler_factory is not None:
                self.lr_schedulers().step()
        batch_size = batch["image"].shape[0]
        # Samples per optimizer step over every rank, as they reach this step (data.global_batch_size).
        self.log(
            "train/global_batch_size", float(batch_size * self.trainer.world_size * accumulate), batch_size=batch_size
        )
        self.log_dict({f"train/{k}": v.detach() for k, v in losses.items()}, prog_bar=False, batch_size=batch_size)
        self.log("train/skipped_steps", self.skipped_steps.float(), batch_size=batch_size)
        self.log("train/lr", float(optimizer.optimizer.param_groups[0]["lr"]), batch_size=batch_size)
        self.log("train/loss_step", losses["loss"].detach(), prog_bar=True, logger=False, batch_size=batch_size)
        limit = self.max_consecutive_skipped_steps
        if limit and int(self.consecutive_skipped_steps) >= limit:
            raise TrainingDiverged(
                f"training diverged: {limit} consecutive steps had a "
                f"non-finite loss or gradient (step {self.global_step}, "
                f"{int(self.skipped_steps)} skipped in all): lower model.optimizer.lr or raise "
                f"model.max_consecutive_skipped_steps (0 = never stop)"
            )
        step = self.global_step
        if (
            completes_step
            and finite
            and self.picture_every_n_steps
            and step % self.picture_every_n_steps == 0
            and self.global_rank == 0
        ):
            log_pictures(self.logger, "train/pictures", training_pictures(batch, outputs), step)
        return losses["loss"].detach()

    def configure_optimizers(self) -> Any:
        optimizer = self.optimizer_factory(params=self.net.parameters())
        if self.lr_factor != 1.0:  # model.lr_scaling, before the schedule reads its base rate
            for group in optimizer.param_groups:
                group["lr"] *= self.lr_factor
        if self.scheduler_factory is None:
            return optimizer
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": self.scheduler_factory(optimizer), "interval": "step"},
        }

    # ------------------------------------------------------------------------ validation and test
    def _stream(self, batch: dict[str, torch.Tensor], protocol: EvaluationProtocol) -> None:
        """Feed the T frames of the batch (B = 1) through the streaming network and the protocol.

        The temporal state persists across batches, so full trajectories (T = 1 per batch) and
        self-contained windows (``new_traj`` on their first frame) are both evaluated correctly.
        """
        if batch["image"].shape[0] != 1:
            raise ValueError("evaluation streams one sequence at a time (batch size 1)")
        for t, outputs, new_traj in self._depth_stream.frames(batch):
            protocol.update(
                outputs["depth"],
                self._depth_stream.evaluated_uncertainty(outputs),
                batch["depth"][:, t],
                new_traj,
                outputs=outputs,
            )

    @staticmethod
    def _first_frame(dataloaders: Any) -> int:
        """Stream position of this rank's first frame (0 in one process), see StreamShardSampler."""
        loader = dataloaders[0] if isinstance(dataloaders, (list, tuple)) and dataloaders else dataloaders
        return int(getattr(getattr(loader, "sampler", None), "first_frame", 0))

    def on_validation_epoch_start(self) -> None:
        self._depth_stream.reset()
        self.val_protocol.reset()
        self.val_protocol.frame_index = self._first_frame(self.trainer.val_dataloaders)

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._stream(batch, self.val_protocol)

    def on_validation_epoch_end(self) -> None:
        self._log_protocol("val", self.val_protocol)

    def on_test_epoch_start(self) -> None:
        self._depth_stream.reset()
        self.test_protocol.reset()
        self.test_protocol.frame_index = self._first_frame(self.trainer.test_dataloaders)

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._stream(batch, self.test_protocol)

    def on_test_epoch_end(self) -> None:
        self._log_protocol("test", self.test_protocol)

    def _log_protocol(self, stage: str, protocol: EvaluationProtocol) -> None:
        results = protocol.compute()
        values = {f"{stage}/{k}": v.float() for k, v in results.items() if torch.is_tensor(v) and v.numel() == 1}
        # An unevaluable AuSE (fewer than 999 pixels) must not become the "best" checkpoint.
        values = {k: torch.nan_to_num(v, nan=float("inf")) if "AuSE" in k else v for k, v in values.items()}
        if f"{stage}/AbsRel" in values and f"{stage}/AuSE_AbsRel" in values:
            # A selection score that a better ranking of worse depths cannot win for free.
            values[f"{stage}/AbsRel_plus_AuSE"] = values[f"{stage}/AbsRel"] + values[f"{stage}/AuSE_AbsRel"]
        self.log_dict(values, sync_dist=False)  # torchmetrics already reduced the states across ranks
        protocol.reset()
        self._depth_stream.reset()

    # ------------------------------------------------------------------------------- checkpoints
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        meta = checkpoint_metadata(self.net)
        if self.run_config is not None:
            meta["run_config"] = self.run_config
        if self.run_record is not None:
            meta["run_record"] = dict(self.run_record)  # flat plain values: weights_only loading
        # The training resolution: the Predictor's and predict.py's default input size.
        try:
            datamodule = getattr(self.trainer, "datamodule", None)
        except RuntimeError:  # not attached to a Trainer (a checkpoint saved by hand)
            datamodule = None
        size = getattr(datamodule, "image_size", None) or ((self.run_config or {}).get("data") or {}).get("image_size")
        if size is not None:
            meta["input_size"] = [int(v) for v in size]
        spacing = frame_spacing(getattr(datamodule, "source_options", None))
        if spacing is not None:
            meta["frame_spacing"] = spacing
        checkpoint["m4depthu"] = meta
