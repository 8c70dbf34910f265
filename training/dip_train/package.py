"""Package exported graphs for shipping: one shared external-data weights file plus a manifest.

Each exported graph (``export.py``) embeds every weight (~20 MB at the shipped size), and the
runtime needs four graphs (forward and forward+VJP at batch 1 and 8). The weights are the same
tensors in all four, so this module rewrites the graphs to reference ONE weights file with ONNX
external data (``data_location = EXTERNAL``, ``location`` / ``offset`` / ``length``), each
distinct byte string stored once (deduplicated by content, across and within graphs), at
``ALIGN``-byte aligned offsets. Initializers under ``--min-bytes`` (scalars, shapes) stay inline.

``--fp16`` stores the external float32 weights as float16: each becomes a float16 initializer
``<name>__f16`` plus a standard ``Cast(to=FLOAT)`` node producing ``<name>``, so the graph's
interface and arithmetic stay float32 (tract folds the casts at load). This halves the file and
changes outputs by the float16 rounding of the weights (measured by ``fp16_error``; opt-in).

Output folder (``--out``):
- ``<name>_{fwd,vjp}_b<B>.onnx`` (and ``<name>_{fwdres,bwd}_b<B>.onnx`` when the source has
  both): the graphs, weights by reference;
- ``<name>_<piece>-<mode>_b<B>.onnx`` (when the source has all of them and ``config`` gives
  the layer count): the layer pieces of ``export.export_layered``, kind ``piece``;
- ``<name>_weights.bin``: the shared weights;
- ``<name>_schedule.json`` (copied from ``--schedule`` when given);
- ``manifest.json``: format, model config, per-graph facts, sizes, sha256 of every file,
  the source graphs' sha256 and any ``--extra`` JSON (training data, commit, metrics).

CLI (from training/):
    ../.venv/bin/python -m dip_train.package --src /tmp/shipped --name student \\
        --schedule /tmp/shipped/student_schedule.json --config runs/x/config.json --out ../models
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

FORMAT = "dip-model-package/1"
ALIGN = 64
KINDS = ("fwd", "vjp")
# The VJP split at its residuals (export.split_vjp_fns): packaged when both files exist.
SPLIT_KINDS = ("fwdres", "bwd")
# The layer pieces (export.export_layered): ``<name>_<piece>-<mode>_b<B>.onnx``, packaged
# with kind "piece" when the source has every piece of the model in every mode.
PIECE_MODES = ("fwd", "fwdres", "bwd")


def piece_names(layers: int) -> list[str]:
    """The layer pieces of a model with ``layers`` encoder layers, in execution order."""
    return ["pre"] + [f"{k}{i}" for i in range(layers) for k in ("base", "ctrl")] + ["post"]


class PackageError(ValueError):
    """A source graph is missing or cannot be packaged (the message names the file)."""


def sha256_file(path: str) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def graph_name(name: str, kind: str, batch: int) -> str:
    """File name of one graph, as export.py writes it."""
    return f"{name}_{kind}_b{batch}.onnx"


class WeightsWriter:
    """Appends distinct byte strings to one file at aligned offsets; identical bytes share one."""

    def __init__(self, path: str):
        self.path = path
        self.f = open(path, "wb")
        self.offset = 0
        self.index: dict[str, tuple[int, int]] = {}
        self.refs = 0

    def put(self, data: bytes) -> tuple[int, int]:
        """(offset, length) of `data` in the file, writing it if not yet present."""
        self.refs += 1
        key = hashlib.sha256(data).hexdigest()
        if key in self.index:
            return self.index[key]
        pad = (-self.offset) % ALIGN
        if pad:
            self.f.write(b"\0" * pad)
            self.offset += pad
        loc = (self.offset, len(data))
        self.f.write(data)
        self.offset += len(data)
        self.index[key] = loc
        return loc

    def close(self) -> None:
        """Flush and close the file."""
        self.f.close()


def _set_external(t: TensorProto, location: str, offset: int, length: int) -> None:
    t.ClearField("raw_data")
    del t.external_data[:]
    t.data_location = TensorProto.EXTERNAL
    for k, v in (("location", location), ("offset", str(offset)), ("length", str(length))):
        e = t.external_data.add()
        e.key, e.value = k, v


def _raw_bytes(t: TensorProto, path: str) -> bytes:
    if t.data_location == TensorProto.EXTERNAL:
        raise PackageError(f"{path}: initializer {t.name} already uses external data")
    a = numpy_helper.to_array(t)
    return np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<")).tobytes()


def package_graph(m: onnx.ModelProto, path: str, w: WeightsWriter, location: str,
                  min_bytes: int, fp16: bool) -> dict:
    """Move `m`'s large initializers into `w` (in place); returns counts for the manifest."""
    n_ext, n_inline, ext_bytes, casts = 0, 0, 0, []
    new_inits = []
    for t in m.graph.initializer:
        data = _raw_bytes(t, path)
        if len(data) < min_bytes:
            n_inline += 1
            new_inits.append(t)
            continue
        if fp16 and t.data_type == TensorProto.FLOAT:
            a = numpy_helper.to_array(t).astype(np.float32)
            h = a.astype(np.float16)
            if not np.all(np.isfinite(h[np.isfinite(a)])):
                raise PackageError(f"{path}: initializer {t.name} overflows float16")
            nt = numpy_helper.from_array(h, t.name + "__f16")
            casts.append(helper.make_node("Cast", [nt.name], [t.name], to=TensorProto.FLOAT,
                                          name=t.name + "__cast"))
            t = nt
            data = np.ascontiguousarray(h).astype("<f2").tobytes()
        off, ln = w.put(data)
        _set_external(t, location, off, ln)
        n_ext += 1
        ext_bytes += ln
        new_inits.append(t)
    del m.graph.initializer[:]
    m.graph.initializer.extend(new_inits)
    if casts:
        nodes = casts + list(m.graph.node)
        del m.graph.node[:]
        m.graph.node.extend(nodes)
    return {"external": n_ext, "inline": n_inline, "external_bytes_referenced": ext_bytes,
            "casts": len(casts), "nodes": len(m.graph.node)}


def package(src: str, name: str, out: str, batches=(1, 8), schedule: str | None = None,
            config: dict | None = None, fp16: bool = False, min_bytes: int = 1024,
            extra: dict | None = None) -> dict:
    """Package `src`/<name>_{fwd,vjp}_b<B>.onnx into `out`; returns (and writes) the manifest."""
    srcs = [(k, b, os.path.join(src, graph_name(name, k, b))) for b in batches for k in KINDS]
    layers = int((config or {}).get("layers", 0))
    for b in batches:
        split = [(k, b, os.path.join(src, graph_name(name, k, b))) for k in SPLIT_KINDS]
        if all(os.path.isfile(p) for _, _, p in split):
            srcs += split
        pieces = [(f"{pc}-{md}", b, os.path.join(src, graph_name(name, f"{pc}-{md}", b)))
                  for pc in piece_names(layers) for md in PIECE_MODES] if layers else []
        if pieces and all(os.path.isfile(p) for _, _, p in pieces):
            srcs += pieces
    for _, _, p in srcs:
        if not os.path.isfile(p):
            raise PackageError(f"{p}: source graph not found")
    if os.path.abspath(src) == os.path.abspath(out):
        raise PackageError(f"{out}: output folder must differ from the source folder")
    os.makedirs(out, exist_ok=True)
    wname = f"{name}_weights.bin"
    w = WeightsWriter(os.path.join(out, wname))
    graphs, source, unpacked = {}, {}, 0
    try:
        for kind, b, p in srcs:
            try:
                m = onnx.load(p)
            except Exception as e:  # noqa: BLE001 - onnx raises several types
                raise PackageError(f"{p}: cannot read ONNX graph: {e}") from e
            source[os.path.basename(p)] = {"bytes": os.path.getsize(p), "sha256": sha256_file(p)}
            unpacked += os.path.getsize(p)
            facts = package_graph(m, p, w, wname, min_bytes, fp16)
            fn = graph_name(name, kind, b)
            onnx.save(m, os.path.join(out, fn))
            if "-" in kind:  # a layer piece
                pc, md = kind.split("-")
                entry = {"file": fn, "kind": "piece", "piece": pc, "mode": md, "batch": b}
            else:
                entry = {"file": fn, "kind": kind, "batch": b}
            graphs[f"{kind}_b{b}"] = {**entry, **facts}
    finally:
        w.close()
    files = [g["file"] for g in graphs.values()] + [wname]
    if schedule:
        sname = f"{name}_schedule.json"
        if os.path.abspath(schedule) != os.path.abspath(os.path.join(out, sname)):
            shutil.copyfile(schedule, os.path.join(out, sname))
        files.append(sname)
    manifest = {
        "format": FORMAT,
        "name": name,
        "model": config or {},
        "weights": {"file": wname, "dtype": "float16" if fp16 else "float32",
                    "bytes": os.path.getsize(os.path.join(out, wname)),
                    "distinct_tensors": len(w.index), "references": w.refs,
                    "alignment": ALIGN, "min_external_bytes": min_bytes},
        "graphs": graphs,
        "schedule": f"{name}_schedule.json" if schedule else None,
        "files": {f: {"bytes": os.path.getsize(os.path.join(out, f)),
                      "sha256": sha256_file(os.path.join(out, f))} for f in files},
        "source_graphs": source,
    }
    manifest["sizes"] = {"unpacked_graph_bytes": unpacked,
                         "packed_bytes": sum(v["bytes"] for v in manifest["files"].values())}
    if extra:
        manifest.update({k: v for k, v in extra.items() if k not in manifest})
    with open(os.path.join(out, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1)
    return manifest


def verify(out: str) -> dict:
    """Re-read a package's manifest and check every file's size and sha256; returns it."""
    mpath = os.path.join(out, "manifest.json")
    with open(mpath) as f:
        manifest = json.load(f)
    if manifest.get("format") != FORMAT:
        raise PackageError(f"{mpath}: format {manifest.get('format')!r}, expected {FORMAT!r}")
    for fn, d in manifest["files"].items():
        p = os.path.join(out, fn)
        if not os.path.isfile(p):
            raise PackageError(f"{p}: listed in the manifest but missing")
        if os.path.getsize(p) != d["bytes"] or sha256_file(p) != d["sha256"]:
            raise PackageError(f"{p}: size or sha256 differs from the manifest")
    return manifest


def fp16_error(src_graph: str, packed_graph: str, feeds: dict) -> float:
    """Largest over the outputs of max |a - b| / max |a| between two graphs (onnxruntime)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    outs_a = ort.InferenceSession(src_graph, so).run(None, feeds)
    outs_b = ort.InferenceSession(packed_graph, so).run(None, feeds)
    return max(float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(a))), 1e-30))
               for a, b in zip(outs_a, outs_b))


def main(argv=None) -> None:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", required=True, help="folder with the exported graphs")
    ap.add_argument("--name", default="student")
    ap.add_argument("--out", required=True)
    ap.add_argument("--batches", default="1,8")
    ap.add_argument("--schedule", help="schedule JSON to ship with the graphs")
    ap.add_argument("--config", help="JSON with the model config (a run's config.json: its "
                                     "'model' entry, or the config itself)")
    ap.add_argument("--extra", help="JSON file merged into the manifest (data, commit, metrics)")
    ap.add_argument("--fp16", action="store_true", help="store weights as float16 (+ Cast)")
    ap.add_argument("--min-bytes", type=int, default=1024)
    a = ap.parse_args(argv)
    cfg = None
    if a.config:
        with open(a.config) as f:
            c = json.load(f)
        cfg = c.get("model", c)
    extra = None
    if a.extra:
        with open(a.extra) as f:
            extra = json.load(f)
    m = package(a.src, a.name, a.out, [int(x) for x in a.batches.split(",")], a.schedule, cfg,
                a.fp16, a.min_bytes, extra)
    print(json.dumps({"files": m["files"], "sizes": m["sizes"], "weights": m["weights"]},
                     indent=1))


if __name__ == "__main__":
    main()
