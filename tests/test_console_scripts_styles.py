"""m4depthu-export-onnx and m4depthu-convert-tf take ``key=value`` (as the Hydra scripts) and their
``--option`` / positional form alike; bad tokens and missing extras are one line, exit status 2."""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType, SimpleNamespace

import pytest

from m4depthu.inference import onnx_export
from m4depthu.key_value_args import KeyValueArgumentParser
from m4depthu.model import convert_tf_checkpoint
from m4depthu.model.checkpoint import save_network
from tests.helpers import tiny_net


def _parser() -> KeyValueArgumentParser:
    parser = KeyValueArgumentParser(prog="demo")
    parser.add_argument("source", key="src_path")
    parser.add_argument("target", key="out")
    parser.add_argument("--size", key="size", type=int, default=4)
    parser.add_argument("--mode", key="mode", choices=["a", "b"], default="a")
    return parser


def _one_error_line(capsys, excinfo) -> str:
    assert excinfo.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("demo: error: "), lines
    return lines[0]


def test_key_value_and_argparse_forms_parse_alike():
    plain = _parser().parse_args(["in/dir", "out.ckpt", "--size", "8", "--mode=b"])
    keyed = _parser().parse_args(["out=out.ckpt", "size=8", "src_path=in/dir", "mode=b"])
    assert vars(plain) == vars(keyed) == {"source": "in/dir", "target": "out.ckpt", "size": 8, "mode": "b"}
    # a path holding '=' stays a path: as a positional token, as an option's value, as a key's value
    runs = _parser().parse_args(["runs/loss.beta=0.02/tf", "./a=b.ckpt", "--mode", "b"])
    assert (runs.source, runs.target) == ("runs/loss.beta=0.02/tf", "./a=b.ckpt")
    assert _parser().parse_args(["src_path=runs/beta=0.02", "out=-x.ckpt"]).target == "-x.ckpt"


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["in", "out", "sise=3"], ["unknown key 'sise' in 'sise=3'", "src_path, out, size, mode", "./sise=3"]),
        (["in", "out", "size="], ["malformed argument 'size=': no value after '='"]),
        (["in", "out", "=3"], ["malformed argument '=3'"]),
        (["in", "out", "size=big"], ["size=big: not a valid int"]),
        (["in", "out", "mode=c"], ["mode=c: expected one of a, b"]),
        (["in", "out=x"], ["either all as tokens or all as key=value", "src_path=... out=..."]),
        (["src_path=in"], ["missing required argument out=... (or <target> as positional argument 2)"]),
        (["in"], ["missing required argument out=..."]),
        (["in", "out", "size=1", "size=2"], ["size given twice"]),
        (["in", "out", "extra"], ["unrecognized arguments: extra"]),
    ],
)
def test_bad_tokens_are_one_line_naming_the_token_with_exit_status_2(argv, needles, capsys):
    with pytest.raises(SystemExit) as excinfo:
        _parser().parse_args(argv)
    line = _one_error_line(capsys, excinfo)
    for needle in needles:
        assert needle in line, line


def test_a_parser_without_positionals_refuses_a_bare_token(capsys):
    parser = KeyValueArgumentParser(prog="demo")
    parser.add_argument("--ckpt", key="ckpt_path", required=True)
    assert parser.parse_args(["ckpt_path=a=b.ckpt"]).ckpt == "a=b.ckpt"
    with pytest.raises(SystemExit) as excinfo:
        parser.parse_args(["best.ckpt"])
    assert "malformed argument 'best.ckpt': expected key=value with a key among ckpt_path" in _one_error_line(
        capsys, excinfo
    )
    with pytest.raises(SystemExit) as excinfo:
        parser.parse_args([])
    assert "missing required argument ckpt_path=... (or --ckpt ...)" in _one_error_line(capsys, excinfo)


@pytest.fixture
def export_calls(monkeypatch):
    """onnx_export.main with the network loading and the export recorded instead of run (and the
    extras' imports skipped: they are tested below)."""
    calls = []
    monkeypatch.setattr(onnx_export, "require_extra", lambda module, extra, purpose: None)
    net = SimpleNamespace(config=SimpleNamespace(levels=4), uncertainty_mode="relative")  # what main prints
    monkeypatch.setattr(onnx_export, "load_network", lambda path: calls.append(("load", path)) or net)
    monkeypatch.setattr(
        onnx_export,
        "export_onnx",
        lambda net, out, h, w, opset: calls.append(("export", out, h, w, opset)) or Path(out),
    )
    monkeypatch.setattr(
        onnx_export, "compare_with_pytorch", lambda net, path, frames: calls.append(("check", frames)) or {}
    )
    return calls


def test_export_onnx_takes_both_styles(export_calls):
    assert (
        onnx_export.main(["ckpt_path=best.ckpt", "out=m4depthu.onnx", "height=128", "width=256", "check=5", "opset=18"])
        == 0
    )
    keyed = list(export_calls)
    export_calls.clear()
    assert (
        onnx_export.main(
            [
                "--ckpt",
                "best.ckpt",
                "--out",
                "m4depthu.onnx",
                "--height",
                "128",
                "--width",
                "256",
                "--check",
                "5",
                "--opset",
                "18",
            ]
        )
        == 0
    )
    assert (
        keyed
        == export_calls
        == [("load", Path("best.ckpt")), ("export", Path("m4depthu.onnx"), 128, 256, 18), ("check", 5)]
    )


def test_export_onnx_refuses_an_unknown_key_in_one_line(export_calls, capsys):
    with pytest.raises(SystemExit) as excinfo:
        onnx_export.main(["ckpt_path=best.ckpt", "output=m.onnx"])
    assert excinfo.value.code == 2 and not export_calls
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("m4depthu-export-onnx: error: unknown key 'output' in 'output=m.onnx'")


@pytest.mark.parametrize("module, argv", [("onnx", []), ("onnxruntime", ["check=2"])])
def test_export_onnx_without_the_onnx_extra_says_which_extra_to_install(module, argv, monkeypatch, tmp_path, capsys):
    if module != "onnx":
        monkeypatch.setitem(sys.modules, "onnx", ModuleType("onnx"))  # present (its real import is slow)
    monkeypatch.setitem(sys.modules, module, None)  # `import <module>` now fails as if not installed
    out = tmp_path / "m.onnx"
    assert onnx_export.main([f"ckpt_path={tmp_path / 'none.ckpt'}", f"out={out}", *argv]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("m4depthu-export-onnx: error: ") and f"needs the {module} package" in line
    assert 'pip install "m4depthu[onnx]"' in line and 'pip install -e ".[onnx]"' in line
    assert not out.exists()


@pytest.fixture
def convert_calls(monkeypatch):
    """convert_tf_checkpoint.main with TensorFlow's reader, the network and the saving recorded."""
    calls = []
    monkeypatch.setattr(
        convert_tf_checkpoint, "read_tensorflow_variables", lambda path: calls.append(("read", path)) or {}
    )
    monkeypatch.setattr(convert_tf_checkpoint, "M4DepthU", lambda **kwargs: calls.append(("network", kwargs)) or "net")
    monkeypatch.setattr(convert_tf_checkpoint, "load_reference_weights", lambda net, variables: None)
    monkeypatch.setattr(
        convert_tf_checkpoint,
        "save_network",
        lambda net, out, extra: calls.append(("save", out, extra["converted_from"])),
    )
    return calls


def test_convert_tf_takes_both_styles(convert_calls):
    assert (
        convert_tf_checkpoint.main(
            ["out=converted.ckpt", "tf_ckpt_path=tf_dir", "uncertainty_mode=probabilistic", "levels=5"]
        )
        == 0
    )
    keyed = list(convert_calls)
    convert_calls.clear()
    assert (
        convert_tf_checkpoint.main(["tf_dir", "converted.ckpt", "--uncertainty-mode", "probabilistic", "--levels", "5"])
        == 0
    )
    network = {"levels": 5, "uncertainty_mode": "probabilistic", "uncertainty_head_layers": 0}
    assert keyed == convert_calls == [("read", "tf_dir"), ("network", network), ("save", "converted.ckpt", "tf_dir")]


def test_convert_tf_without_tensorflow_says_which_extra_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "tensorflow", None)
    out = tmp_path / "converted.ckpt"
    assert convert_tf_checkpoint.main([f"tf_ckpt_path={tmp_path}", f"out={out}"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(
        "m4depthu-convert-tf: error: converting a TensorFlow checkpoint needs the tensorflow package"
    )
    assert 'pip install "m4depthu[tensorflow]"' in line and 'pip install -e ".[tensorflow]"' in line
    assert not out.exists()


@pytest.mark.slow
def test_export_onnx_in_the_key_value_style_writes_the_graph(tmp_path):
    onnx = pytest.importorskip("onnx")
    save_network(tiny_net(), tmp_path / "net.ckpt")
    out = tmp_path / "step.onnx"
    assert onnx_export.main([f"ckpt_path={tmp_path / 'net.ckpt'}", f"out={out}", "height=64", "width=128"]) == 0
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert (meta["height"], meta["width"]) == ("64", "128")
