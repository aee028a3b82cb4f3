"""The training's model summary: FLOPs only when counted, built on Lightning's public summary API."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import ModelSummary as LightningModelSummary

from m4depthu.training.model_summary import ModelSummary


class Tiny(L.LightningModule):
    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(4, 2)

    def forward(self, x):
        return self.layer(x)


def test_the_summary_prints_flops_only_when_counted_without_lightnings_printing(monkeypatch, capsys):
    # Lightning's own printing (its summarize signature changes between releases) is never used.
    def changed(*args, **kwargs):
        raise AssertionError("Lightning's summarize() was called")

    monkeypatch.setattr(LightningModelSummary, "summarize", staticmethod(changed))
    from lightning.pytorch.callbacks import RichModelSummary

    monkeypatch.setattr(RichModelSummary, "summarize", staticmethod(changed))
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False)
    module = Tiny()
    ModelSummary(max_depth=1).on_fit_start(trainer, module)
    out = capsys.readouterr().out
    assert "Trainable params" in out and "Linear" in out and "FLOPs" not in out

    module.example_input_array = torch.zeros(3, 4)
    ModelSummary(max_depth=1).on_fit_start(trainer, module)
    out = capsys.readouterr().out
    assert "Total FLOPs" in out and "Linear" in out


@pytest.mark.parametrize("depth", [0])
def test_max_depth_0_prints_nothing(capsys, depth):
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False)
    ModelSummary(max_depth=depth).on_fit_start(trainer, Tiny())
    assert "params" not in capsys.readouterr().out
