"""The whole network against the reference: every level and frame, both modes, and streaming."""

import numpy as np
import pytest
import torch

from m4depthu.model import M4DepthU
from m4depthu.model.reference_weights import load_reference_weights
from reference.golden import golden, to_nhwc
from reference.inputs import golden_inputs, golden_weights

KEYS = ("depth", "para", "uncertainty_para", "rel_uncertainty_depth", "uncertainty_depth")


def build(mode: str) -> M4DepthU:
    torch.manual_seed(0)
    model = M4DepthU(uncertainty_mode=mode)
    load_reference_weights(model, golden_weights())
    return model


@pytest.fixture(scope="module")
def inputs():
    return golden_inputs()


def run_sequence(model, batch):
    return model(
        batch["image"], batch["rotation"], batch["translation"], batch["focal"], batch["principal"], batch["new_traj"]
    )


def max_rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / (np.abs(b) + 1e-6)))


def assert_close_to_reference(ours: np.ndarray, theirs: np.ndarray, what) -> None:
    """The reference computes its cost volumes in float16. Its rounding noise (~5e-4) is amplified
    by the gain-20 heads, through the depth conversion near s/rho = tz and through the recurrence:
    our own float16-vs-float32 runs differ by as much (docs/fidelity.md, bench/studies/fidelity_vs_reference.py).
    So: the bulk of the pixels within 1e-3 (median) / 1e-2 (99th percentile), no pixel beyond 5e-2."""
    rel = np.abs(ours - theirs) / (np.abs(theirs) + 1e-6)
    assert np.median(rel) < 1e-3, (what, float(np.median(rel)))
    assert np.quantile(rel, 0.99) < 1e-2, (what, float(np.quantile(rel, 0.99)))
    assert rel.max() < 5e-2, (what, float(rel.max()))


@pytest.mark.parametrize("mode", ["relative", "probabilistic"])
def test_training_forward_matches_reference_every_level_and_frame(mode, inputs):
    ref = golden(f"model_golden_{mode}")
    with torch.no_grad():
        outputs = run_sequence(build(mode), inputs)
    for level in range(1, 7):
        np.testing.assert_array_equal(to_nhwc(outputs[0][level - 1]["depth"]), ref[f"t0_lvl{level}_depth"])
        for t in (1, 2):
            for key in KEYS:
                ours = to_nhwc(outputs[t][level - 1][key])
                theirs = ref[f"t{t}_lvl{level}_{key}"]
                assert ours.shape == theirs.shape
                assert_close_to_reference(ours, theirs, (t, level, key))
                if level >= 4:  # coarse levels see little amplified float16 noise
                    assert max_rel(ours, theirs) < 1e-3, (t, level, key, max_rel(ours, theirs))


def test_streaming_matches_reference_and_training_mode(inputs):
    ref = golden("model_golden_inference")
    model = build("relative")
    state = None
    streamed = []
    with torch.no_grad():
        for t in range(3):
            out, state = model.step(
                inputs["image"][:, t],
                inputs["rotation"][:, t],
                inputs["translation"][:, t],
                inputs["focal"],
                inputs["principal"],
                new_traj=t == 0,
                state=state,
            )
            streamed.append(out)
        sequence = run_sequence(model, inputs)
    for t in (1, 2):
        for key, value in streamed[t].items():
            assert value.shape == (2, 1, 128, 128)
            assert_close_to_reference(to_nhwc(value), ref[f"infer_t{t}_{key}"], (t, key))
        # Streaming and training mode are the same computation.
        full = model.full_resolution_outputs(sequence[t][0], (128, 128))
        for key in streamed[t]:
            torch.testing.assert_close(streamed[t][key], full[key], rtol=1e-5, atol=1e-5)
    assert torch.all(streamed[0]["depth"] == 1000.0)


def test_streaming_reset_on_new_trajectory(inputs):
    model = build("relative")

    def args(t):
        return (
            inputs["image"][:, t],
            inputs["rotation"][:, t],
            inputs["translation"][:, t],
            inputs["focal"],
            inputs["principal"],
        )

    with torch.no_grad():
        _, state = model.step(*args(0), new_traj=True, state=None)
        first, state = model.step(*args(1), new_traj=False, state=state)
        _, state = model.step(*args(2), new_traj=False, state=state)
        # A new trajectory ignores the old memory: same result as a fresh start.
        _, state = model.step(*args(0), new_traj=True, state=state)
        again, _ = model.step(*args(1), new_traj=False, state=state)
    for key in first:
        torch.testing.assert_close(first[key], again[key])
    with pytest.raises(ValueError, match="new_traj"):
        model.step(*args(1), new_traj=False, state=None)


def test_trainable_parameter_count():
    model = M4DepthU()
    assert sum(p.numel() for p in model.parameters() if p.requires_grad) == 4_506_932


def test_input_size_must_be_multiple_of_64():
    model = M4DepthU()
    with pytest.raises(ValueError, match="multiple of 2\\^levels = 64"):
        model.encode(torch.zeros(1, 3, 100, 128))
