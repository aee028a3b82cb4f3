"""LightningDataModule for every registered dataset (Mid-Air, KITTI, TartanAir, synthetic Mid-Air, ...).

* ``fit``: training windows (:class:`~m4depthu.data.windows.TrainingWindowDataset`, shuffled by
  :class:`~m4depthu.data.windows.WindowSampler`, ``batch_size`` windows, last incomplete batch
  dropped) and, if ``val_split`` is set, validation streams: by default whole trajectories frame
  by frame (:class:`~m4depthu.data.windows.StreamingDataset`, what the test measures), or with
  ``val_seq_len`` non-overlapping ``val_seq_len``-row chunks (offset 0, no augmentation,
  ``new_traj = [True, False, …]``, evaluation masks), batch 1. ``val_trajectories`` holds whole
  trajectories of the training split out for validation. A training split that shares a
  trajectory name with the validation or test split is refused (:func:`check_disjoint_splits`).
  The validation dataset may be another dataset kind (the reference validated its Mid-Air
  training on KITTI ``kitti-raw-filtered/val_data`` with 4-frame sequences).
* ``validate``: the validation sequences only. ``test``/``predict``: frame streaming
  (:class:`~m4depthu.data.windows.StreamingDataset`), T = 1, B = 1.
* ``synthetic``: when given (a dict of keyword arguments for
  ``m4depthu.data.synthetic.generate_synthetic_midair``), a Mid-Air-format dataset is generated
  into ``root`` on first use and its split CSVs are built there (``<root>/splits/{train,test}_data``)
  with :mod:`m4depthu.data.midair_splits`; it is then read with the normal Mid-Air code.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
from torch.utils.data import DataLoader

from m4depthu.data.base import AugmentationFlags, FrameSource
from m4depthu.data.csv_split import SplitError, list_split_files, select_trajectories, trajectory_name
from m4depthu.data.flight_lengths import check_flight_lengths
from m4depthu.data.registry import RegisteredSources, get_source, import_source_module
from m4depthu.data.resumable_loader import ResumableDataLoader
from m4depthu.data.stream_shard_sampler import StreamShardSampler
from m4depthu.data.windows import StreamingDataset, TrainingWindowDataset, WindowSampler

#: Dataset kinds → frame source classes: a read-only view of the registry (m4depthu.data.registry),
#: kept for code that imported the former table.
SOURCES: Mapping[str, type[FrameSource]] = RegisteredSources()

_SYNTHETIC_MARKER = ".m4depthu_synthetic_complete"


def make_source(
    kind: str,
    root: str | Path,
    split: str | Path,
    image_size: tuple[int, int] | None = None,
    *,
    include: Collection[str] | None = None,
    exclude: Collection[str] | None = None,
    **options: Any,
) -> FrameSource:
    """Frame source of a registered dataset kind ("midair", "kitti", "tartanair", "tum_rgbd", ...),
    optionally a subset of its trajectories; ``options``: the extra keys the kind takes
    (:attr:`~m4depthu.data.base.FrameSource.options`).

    Raises:
        UnknownDatasetKind: a kind no source registered (a ``ValueError`` naming the registered kinds).
    """
    size = None if image_size is None else tuple(image_size)
    return get_source(kind)(root, split, size, include=include, exclude=exclude, **options)  # type: ignore[arg-type]


def check_disjoint_splits(splits: Mapping[str, Sequence[Path]]) -> None:
    """Raise if two splits share a trajectory name (the same flight or drive, in any climate folder).

    Args:
        splits: ``{"train": csv paths, "val": ..., "test": ...}``.

    Raises:
        SplitError: naming both splits and up to five shared trajectories.
    """
    names = {stage: {trajectory_name(p) for p in paths} for stage, paths in splits.items()}
    stages = list(names)
    for i, a in enumerate(stages):
        for b in stages[i + 1 :]:
            shared = sorted(names[a] & names[b])
            if shared:
                raise SplitError(
                    f"the {a} and {b} splits share {len(shared)} trajectories, e.g. {shared[:5]} (Mid-Air renders each "
                    f"flight in every climate, so a name means one flight): model selection would see data it is "
                    f"trained or tested on; hold them out with data.val_trajectories or choose disjoint splits"
                )


def prepare_synthetic_midair(root: str | Path, **generator_kwargs: Any) -> Path:
    """Generate the synthetic Mid-Air dataset into ``root`` and its splits into ``root/splits``.

    The generator itself returns at once when ``root`` already holds a dataset made with the same
    parameters; the splits are rebuilt only when the generator's completion marker changed.
    Returns the Mid-Air root (the folder holding ``Kite_training/``) the split paths refer to.
    """
    from m4depthu.data.midair_splits import generate_training_splits
    from m4depthu.data.synthetic import generate_synthetic_midair
    from m4depthu.data.synthetic.generate import generation_lock

    root = Path(root)
    with generation_lock(root):  # runs started together generate the set and its splits once
        root.mkdir(parents=True, exist_ok=True)
        generated = Path(generate_synthetic_midair(root, **generator_kwargs))
        stamp = "\n".join(sorted(p.read_text() for p in generated.glob("*complete*.json"))) or repr(generator_kwargs)
        marker = root / _SYNTHETIC_MARKER
        if not marker.is_file() or marker.read_text() != stamp or not (root / "splits").is_dir():
            generate_training_splits(generated, root / "splits")
            marker.write_text(stamp)
    return generated


class M4DepthDataModule(L.LightningDataModule):
    """Data for training (windows), validation (sequences) and test (frame streams).

    Args:
        kind: dataset kind of the train/test splits, a registered kind (m4depthu.data.registry):
            "midair", "kitti", "tartanair", "kitti_rmvd", or one ``source_module`` registers.
        root: dataset root (CSV paths are relative to it).
        train_split, test_split: split folders or shipped names (e.g. "midair/train_data"); None = unused.
        val_split: validation split (None disables validation).
        image_size: (H, W) fed to the network; None = the dataset default.
        seq_len: frames per training window (4). db_seq_len: rows per chunk (8).
        batch_size: training windows per batch on each device (3).
        global_batch_size: windows per optimizer step over every device and accumulated batch, as
            train.py resolved it (training/global_batch.py: it sets ``batch_size`` from it); kept
            for the record, None = not resolved.
        num_workers: DataLoader worker processes.
        augment: enable training augmentation; ``augmentations`` optionally overrides the
            per-dataset flags (keys of :class:`~m4depthu.data.base.AugmentationFlags`).
        seed: seed of the window offsets, augmentations and shuffle.
        val_kind, val_root, val_image_size: validation dataset (default: same as training).
        val_trajectories: trajectory names (CSV file names without extension, e.g. ``traj_0001``)
            held out for validation: left out of ``train_split`` and the only ones read from
            ``val_split`` (so both may name the same folder). None = all of ``val_split``.
        val_seq_len: None (default) streams whole validation trajectories frame by frame, as the
            test protocol does; an integer cuts them into self-contained windows of that many
            frames (the reference's KITTI validation: 4).
        synthetic: kwargs for the synthetic generator (see module docstring), or None.
        split_hint: text appended to a "split not found" error (e.g. how to generate the split).
        pin_memory, persistent_workers: DataLoader options.
        frame_cache_mb: decoded frames each split's source keeps in memory (MiB, 0 = none; see
            :meth:`~m4depthu.data.base.FrameSource.frame`); per process, so per loader worker too.
        source_module: dotted name of a module imported first, whose frame sources register
            themselves (a dataset defined outside m4depthu: docs/data.md, "Adding a dataset").
        schedule: the training schedule this data option declares (``conf/schedule/<name>.yaml``,
            read by train.yaml's defaults list); recorded here, unused by the data module.
        **source_options: the extra keys of ``kind``'s frame source (its ``options``, e.g.
            ``data=tum_rgbd``'s ``intrinsics``, ``split_fractions``); a key it does not take is refused.
    """

    def __init__(
        self,
        kind: str = "midair",
        root: str | Path = "data/midair",
        train_split: str | Path | None = "midair/train_data",
        val_split: str | Path | None = None,
        test_split: str | Path | None = "midair/test_data",
        image_size: tuple[int, int] | list[int] | None = None,
        seq_len: int = 4,
        db_seq_len: int = 8,
        batch_size: int = 3,
        num_workers: int = 0,
        augment: bool = True,
        augmentations: Mapping[str, bool] | None = None,
        seed: int = 0,
        val_kind: str | None = None,
        val_root: str | Path | None = None,
        val_image_size: tuple[int, int] | list[int] | None = None,
        val_seq_len: int | None = None,
        val_trajectories: Sequence[str] | None = None,
        synthetic: Mapping[str, Any] | None = None,
        split_hint: str | None = None,
        pin_memory: bool = False,
        persistent_workers: bool = False,
        frame_cache_mb: float = 0,
        global_batch_size: int | None = None,
        source_module: str | None = None,
        schedule: str | None = None,
        **source_options: Any,
    ) -> None:
        super().__init__()
        if frame_cache_mb < 0:
            raise ValueError(f"M4DepthDataModule: data.frame_cache_mb must be >= 0, got {frame_cache_mb}")
        self.frame_cache_bytes = int(frame_cache_mb * 2**20)
        import_source_module(source_module)
        self.source_module = source_module
        # an unknown kind fails here, naming the registered ones; so does a key the kind does not take
        self.source_options = get_source(kind).check_options(source_options)
        self.schedule = schedule
        if val_kind is not None:
            get_source(val_kind)
        self.kind = kind
        self.root = Path(root)
        self.train_split, self.val_split, self.test_split = train_split, val_split, test_split
        self.image_size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        self.seq_len, self.db_seq_len = seq_len, db_seq_len
        self.batch_size, self.num_workers = batch_size, num_workers
        self.global_batch_size = global_batch_size
        self.augment, self.seed = augment, seed
        self.augmentations = None if augmentations is None else AugmentationFlags(**dict(augmentations))
        self.val_kind = val_kind or kind
        self.val_root = Path(val_root) if val_root is not None else self.root
        if val_image_size is not None:
            self.val_image_size: tuple[int, int] | None = (int(val_image_size[0]), int(val_image_size[1]))
        else:
            self.val_image_size = self.image_size if self.val_kind == kind else None
        self.val_seq_len = None if val_seq_len is None else int(val_seq_len)
        self.val_trajectories = None if val_trajectories is None else [str(n) for n in val_trajectories]
        self.synthetic = None if synthetic is None else dict(synthetic)
        self.split_hint = split_hint
        self._data_root: Path | None = None
        self.pin_memory, self.persistent_workers = pin_memory, persistent_workers
        self.train_dataset: TrainingWindowDataset | None = None
        self.val_dataset: TrainingWindowDataset | StreamingDataset | None = None
        self.test_dataset: StreamingDataset | None = None

    @property
    def source_class(self) -> type[FrameSource]:
        """The registered frame source of the train/test kind (its class attributes are the evaluation rules)."""
        return get_source(self.kind)

    @property
    def val_source_class(self) -> type[FrameSource]:
        """The registered frame source of the validation kind."""
        return get_source(self.val_kind)

    @property
    def depth_is_sparse(self) -> bool:
        """Ground truth of the train/test kind is sparse (KITTI)."""
        return self.source_class.depth_is_sparse

    @property
    def val_depth_is_sparse(self) -> bool:
        """Ground truth of the validation kind is sparse (KITTI)."""
        return self.val_source_class.depth_is_sparse

    def prepare_data(self) -> None:
        """Generate the synthetic dataset if configured (runs once, on rank 0 under DDP)."""
        if self.synthetic is not None:
            self._data_root = prepare_synthetic_midair(self.root, **self.synthetic)

    def _require(self, split: str | Path | None, what: str) -> str | Path:
        if split is None:
            raise ValueError(f"M4DepthDataModule: no {what} split configured (set data.{what}_split)")
        return split

    def _source(
        self, kind: str, root: Path, split: str | Path, size: tuple[int, int] | None, **select: Any
    ) -> FrameSource:
        options = self.source_options if kind == self.kind else {}
        try:
            source = make_source(kind, root, split, size, **select, **options)
        except SplitError as exc:
            if self.split_hint and "split folder not found" in str(exc):
                raise SplitError(f"{exc}; {self.split_hint}") from exc
            raise
        source.frame_cache_bytes = self.frame_cache_bytes
        return source

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets of ``stage`` ("fit", "validate", "test", "predict" or None = all)."""
        if self.synthetic is not None:
            self.prepare_data()
        data_root = self._data_root or self.root
        val_root = self.val_root if self.val_root != self.root else data_root
        if stage in ("fit", None) and (self.train_split is not None or stage == "fit"):
            source = self._source(
                self.kind, data_root, self._require(self.train_split, "train"), self.image_size, exclude=self._held_out
            )
            check_flight_lengths(
                source,
                self.db_seq_len,
                "train",
                f"rows of a training window's chunk (data.db_seq_len={self.db_seq_len})",
            )
            self.train_dataset = TrainingWindowDataset(
                source,
                seq_len=self.seq_len,
                db_seq_len=self.db_seq_len,
                seed=self.seed,
                augment=self.augment,
                augmentations=self.augmentations,
            )
        if stage in ("fit", "validate", None) and (self.val_split is not None or stage == "validate"):
            source = self._source(
                self.val_kind,
                val_root,
                self._require(self.val_split, "val"),
                self.val_image_size,
                include=self.val_trajectories,
            )
            if self.val_seq_len is None:
                check_flight_lengths(source, 2, "val", "an evaluated flight needs (its first frame is never scored)")
                self.val_dataset = StreamingDataset(source, evaluation=True)
            else:
                check_flight_lengths(
                    source, self.val_seq_len, "val", f"of a validation window (data.val_seq_len={self.val_seq_len})"
                )
                self.val_dataset = TrainingWindowDataset(
                    source, seq_len=self.val_seq_len, db_seq_len=self.val_seq_len, augment=False, evaluation=True
                )
        if stage in ("fit", None) and self.train_dataset is not None and self._splits_are_csv_folders:
            check_disjoint_splits(self.split_files())
        if stage in ("test", "predict") or (stage is None and self.test_split is not None):
            source = self._source(self.kind, data_root, self._require(self.test_split, "test"), self.image_size)
            check_flight_lengths(source, 2, "test", "an evaluated flight needs (its first frame is never scored)")
            self.test_dataset = StreamingDataset(source, evaluation=True)

    def check(self, test: bool = True) -> None:
        """Build the training and validation (and ``test``) splits now, so that a missing dataset,
        split file or an overlap of splits is reported before a run creates anything."""
        self.setup("fit")
        if test and self.test_split is not None:
            self.setup("test")

    @property
    def _splits_are_csv_folders(self) -> bool:
        """Every split is read from split CSVs (a recording cut in time keeps its parts apart itself)."""
        return self.source_class.reads_split_csvs and (self.val_split is None or self.val_source_class.reads_split_csvs)

    @property
    def _held_out(self) -> list[str] | None:
        """Trajectories kept out of training (only when there is a validation split to use them)."""
        return self.val_trajectories if self.val_split is not None else None

    def split_files(self) -> dict[str, list[Path]]:
        """CSV files of each configured split after the validation hold-out (no dataset root needed).

        Returns:
            ``{"train": ..., "val": ..., "test": ...}`` for the splits that are set; the test split
            only if its CSVs are present (it is not needed to train; the synthetic splits exist
            once the set is generated).
        """
        files: dict[str, list[Path]] = {}
        for stage, split, select in (
            ("train", self.train_split, {"exclude": self._held_out}),
            ("val", self.val_split, {"include": self.val_trajectories}),
        ):
            if split is not None:
                files[stage] = select_trajectories(list_split_files(split), split=split, **select)
        if self.test_split is not None:
            try:
                files["test"] = list_split_files(self.test_split)
            except SplitError:
                pass
        return files

    def _loader(self, dataset: Any, loader_class: type[DataLoader] = DataLoader, **kwargs: Any) -> DataLoader:
        return loader_class(
            dataset,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers and self.num_workers > 0,
            **kwargs,
        )

    def train_dataloader(self) -> DataLoader:
        if self.train_dataset is None:
            self.setup("fit")
        assert self.train_dataset is not None
        sampler = WindowSampler(self.train_dataset, shuffle=True, seed=self.seed)
        # Resumable mid-epoch: Lightning keeps how many batches of the epoch were trained on.
        return self._loader(
            self.train_dataset,
            batch_size=self.batch_size,
            sampler=sampler,
            drop_last=True,
            loader_class=ResumableDataLoader,
        )

    def val_dataloader(self) -> DataLoader | list:
        if self.val_dataset is None:
            if self.val_split is None:
                return []
            self.setup("validate")
        assert self.val_dataset is not None
        if isinstance(self.val_dataset, StreamingDataset):  # whole trajectories per rank, as the test
            sizes, frames = [len(trajectory) for trajectory in self.val_dataset.source.trajectories], 1
        else:  # windows are self-contained streams: under DDP each rank takes a contiguous share
            sizes, frames = [1] * len(self.val_dataset), int(self.val_seq_len or 1)
        return self._loader(self.val_dataset, batch_size=1, sampler=StreamShardSampler(sizes, frames_per_item=frames))

    def test_dataloader(self) -> DataLoader:
        if self.test_dataset is None:
            self.setup("test")
        assert self.test_dataset is not None
        # Whole trajectories per rank, in order, so the temporal state is never broken.
        sizes = [len(trajectory) for trajectory in self.test_dataset.source.trajectories]
        return self._loader(self.test_dataset, batch_size=1, sampler=StreamShardSampler(sizes))

    def predict_dataloader(self) -> DataLoader:
        return self.test_dataloader()
