"""Every JSON file the project writes is strict JSON: NaN and inf are written as null."""

from __future__ import annotations

import json

import numpy as np
import torch

from m4depthu.result_files import write_json


def _strict(text: str):
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_metrics_are_written_as_null(tmp_path):
    path = write_json(
        tmp_path / "metrics.json",
        {
            "methods": {
                "M4Depth+U_rho": {
                    "AbsRel": float("nan"),
                    "RMSE": float("inf"),
                    "NLL": np.float32(-np.inf),
                    "Delta1": np.float64(0.5),
                    "frames": np.int64(3),
                    "AuSE": torch.tensor(0.25),
                }
            },
            "image_size": (64, 64),
        },
    )
    data = _strict(path.read_text())
    assert data["methods"]["M4Depth+U_rho"] == {
        "AbsRel": None,
        "RMSE": None,
        "NLL": None,
        "Delta1": 0.5,
        "frames": 3,
        "AuSE": 0.25,
    }
    assert data["image_size"] == [64, 64]
