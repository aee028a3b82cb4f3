"""The model summary printed at the start of training, without a FLOPs count it cannot make.

Lightning counts FLOPs only with an ``example_input_array``; without one its summary prints a
``FLOPs`` column of zeros and ``Total FLOPs: 0``, which reads as a measurement. This summary
leaves them out when the count is 0 (docs/performance.md has the measured FLOPs per frame). It is
built from the public ``lightning.pytorch.utilities.model_summary.summarize`` and the properties of
the summary it returns, so it depends on no signature of Lightning's own printing.
"""

from __future__ import annotations

from typing import Any

import lightning as L
from lightning.pytorch.callbacks import ModelSummary as LightningModelSummary
from lightning.pytorch.utilities.model_summary import get_formatted_model_size, get_human_readable_count, summarize


class ModelSummary(LightningModelSummary):
    """Lightning's model summary as a rich table, with FLOPs only when they were counted.

    Args:
        max_depth: depth of the layer nesting shown (0 = no summary).
        header_style: rich style of the table's header.
    """

    def __init__(self, max_depth: int = 1, header_style: str = "bold magenta", **_: Any) -> None:
        super().__init__(max_depth=max_depth)
        self.max_depth = int(max_depth)
        self.header_style = header_style

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self.max_depth or not trainer.is_global_zero:
            return
        from rich import get_console
        from rich.table import Table

        summary = summarize(pl_module, max_depth=self.max_depth)
        flops = int(summary.total_flops)
        columns = [
            ("Name", summary.layer_names),
            ("Type", summary.layer_types),
            ("Params", [get_human_readable_count(n) for n in summary.param_nums]),
            ("Mode", ["train" if mode else "eval" for mode in summary.training_modes]),
        ]
        if flops:
            columns.append(("FLOPs", [get_human_readable_count(sum(c.values())) for c in summary.flop_counts.values()]))
        if pl_module.example_input_array is not None:
            columns += [
                ("In sizes", [str(s) for s in summary.in_sizes]),
                ("Out sizes", [str(s) for s in summary.out_sizes]),
            ]
        table = Table(header_style=self.header_style)
        table.add_column(" ", style="dim")
        for name, _ in columns:
            table.add_column(name, justify="right" if name in ("Params", "FLOPs") else "left")
        rows = [list(row) for row in zip(*(values for _, values in columns))]
        leftover = int(summary.total_parameters) - int(summary.total_layer_params)
        if leftover > 0:  # parameters of the module itself, outside its layers (as Lightning's summary)
            rows.append(
                [
                    {"Name": "Other params", "Params": get_human_readable_count(leftover)}.get(name, "n/a")
                    for name, _ in columns
                ]
            )
        for index, row in enumerate(rows):
            table.add_row(str(index), *row)
        console = get_console()
        console.print(table)
        trainable, total = int(summary.trainable_parameters), int(summary.total_parameters)
        modes = summary.total_training_modes
        grid = Table.grid(expand=True)
        grid.add_column()
        grid.add_row(f"[bold]Trainable params[/]: {get_human_readable_count(trainable)}")
        grid.add_row(f"[bold]Non-trainable params[/]: {get_human_readable_count(total - trainable)}")
        grid.add_row(f"[bold]Total params[/]: {get_human_readable_count(total)}")
        grid.add_row(f"[bold]Total estimated model params size (MB)[/]: {get_formatted_model_size(summary.model_size)}")
        grid.add_row(f"[bold]Modules in train mode[/]: {modes['train']}, [bold]in eval mode[/]: {modes['eval']}")
        if flops:
            grid.add_row(f"[bold]Total FLOPs[/]: {get_human_readable_count(flops)}")
        console.print(grid)
