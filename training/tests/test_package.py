"""Packaging: one shared, deduplicated external-data weights file, manifest, parity."""

import json
import os
import shutil

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from dip_train import export, package
from dip_train.golden import random_inputs
from dip_train.model import TINY

GOLDEN = os.path.join(os.path.dirname(__file__), "..", "golden")
MIN = 256  # the tiny model's weights are small; package most of them


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("pkg"))
    m = package.package(GOLDEN, "tiny", out, (1, 8), os.path.join(GOLDEN, "tiny_schedule.json"),
                        TINY.to_dict(), min_bytes=MIN, extra={"weights_note": "random init"})
    return out, m


def _run(path, feeds):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    return ort.InferenceSession(path, so).run(None, feeds)


def _feeds(kind, b):
    inp = random_inputs(np.random.default_rng(5), TINY, b)
    names = export.INPUT_NAMES + (["v"] if kind == "vjp" else [])
    return {k: inp[k] for k in names}


def test_packaged_graphs_give_bit_identical_outputs_in_onnxruntime(packed):
    out, _ = packed
    for kind in package.KINDS:
        for b in (1, 8):
            fn = package.graph_name("tiny", kind, b)
            f = _feeds(kind, b)
            for a, c in zip(_run(os.path.join(GOLDEN, fn), f), _run(os.path.join(out, fn), f)):
                np.testing.assert_array_equal(a, c)


def test_weights_are_stored_once_across_the_four_graphs(packed):
    out, m = packed
    w = m["weights"]
    assert w["references"] >= 4 * w["distinct_tensors"]  # every weight is in all 4 graphs
    assert m["sizes"]["packed_bytes"] < 0.5 * m["sizes"]["unpacked_graph_bytes"]
    seen = set()
    for g in m["graphs"].values():
        model = onnx.load(os.path.join(out, g["file"]), load_external_data=False)
        for t in model.graph.initializer:
            if t.data_location != onnx.TensorProto.EXTERNAL:
                assert len(t.raw_data) < MIN or t.raw_data == b""
                continue
            kv = {e.key: e.value for e in t.external_data}
            assert kv["location"] == "tiny_weights.bin"
            off, ln = int(kv["offset"]), int(kv["length"])
            assert off % package.ALIGN == 0 and off + ln <= w["bytes"]
            seen.add((off, ln))
    assert len(seen) == w["distinct_tensors"]


def test_manifest_lists_sha256_of_every_file_and_verify_accepts_it(packed):
    out, m = packed
    listed = set(m["files"])
    on_disk = set(os.listdir(out)) - {"manifest.json"}
    assert listed == on_disk
    assert m["model"]["d"] == TINY.d and m["weights_note"] == "random init"
    assert m["schedule"] == "tiny_schedule.json"
    assert package.verify(out)["name"] == "tiny"


def test_verify_names_a_tampered_file(packed, tmp_path):
    out, _ = packed
    copy = str(tmp_path / "p")
    shutil.copytree(out, copy)
    with open(os.path.join(copy, "tiny_weights.bin"), "r+b") as f:
        f.seek(100)
        f.write(b"\x01\x02")
    with pytest.raises(package.PackageError, match="tiny_weights.bin"):
        package.verify(copy)


def test_verify_rejects_a_manifest_of_another_format(packed, tmp_path):
    out, _ = packed
    copy = str(tmp_path / "q")
    shutil.copytree(out, copy)
    p = os.path.join(copy, "manifest.json")
    with open(p) as f:
        m = json.load(f)
    m["format"] = "something-else"
    with open(p, "w") as f:
        json.dump(m, f)
    with pytest.raises(package.PackageError, match="manifest.json"):
        package.verify(copy)


def test_missing_source_graph_is_named(tmp_path):
    with pytest.raises(package.PackageError, match="tiny_fwd_b3.onnx"):
        package.package(GOLDEN, "tiny", str(tmp_path / "o"), (3,))


def test_fp16_halves_the_weights_and_stays_close(tmp_path):
    out = str(tmp_path / "h")
    m = package.package(GOLDEN, "tiny", out, (1,), min_bytes=MIN, fp16=True)
    m32 = package.package(GOLDEN, "tiny", str(tmp_path / "f"), (1,), min_bytes=MIN)
    assert m["weights"]["dtype"] == "float16"
    assert m["weights"]["bytes"] <= 0.5 * m32["weights"]["bytes"] + package.ALIGN * 64
    for kind in package.KINDS:
        fn = package.graph_name("tiny", kind, 1)
        err = package.fp16_error(os.path.join(GOLDEN, fn), os.path.join(out, fn),
                                 _feeds(kind, 1))
        assert 0 < err < 1e-2, err


def test_layer_pieces_are_packaged_sharing_the_weights_of_the_whole_graphs(tmp_path):
    from dip_train.golden import tiny_params

    cfg, p = tiny_params(seed=7)
    src = str(tmp_path / "src")
    export.export_model(p, cfg, src, "t", batches=(1,), layered=(1,))
    whole = package.package(src, "t", str(tmp_path / "whole"), (1,), None, None, min_bytes=MIN)
    m = package.package(src, "t", str(tmp_path / "pkg"), (1,), None, cfg.to_dict(),
                        min_bytes=MIN)
    pieces = {k: g for k, g in m["graphs"].items() if g["kind"] == "piece"}
    names = package.piece_names(cfg.layers)
    assert len(pieces) == len(names) * len(package.PIECE_MODES)
    assert {(g["piece"], g["mode"]) for g in pieces.values()} == {
        (pc, md) for pc in names for md in package.PIECE_MODES}
    # Without the config (no layer count) the pieces are left out.
    assert not any(g["kind"] == "piece" for g in whole["graphs"].values())
    # The pieces reference the same weight bytes: the weights file does not grow.
    assert m["weights"]["bytes"] == whole["weights"]["bytes"]
    package.verify(str(tmp_path / "pkg"))
    # A packaged piece gives the source piece's outputs.
    feeds = {"h": np.random.default_rng(1).standard_normal((1, cfg.tokens + 1, cfg.d))
             .astype(np.float32)}
    a = _run(os.path.join(src, "t_base0-fwd_b1.onnx"), feeds)
    b = _run(os.path.join(str(tmp_path / "pkg"), "t_base0-fwd_b1.onnx"), feeds)
    assert np.array_equal(a[0], b[0])
