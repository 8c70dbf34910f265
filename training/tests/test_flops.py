"""The analytic FLOP count equals the matrix-product FLOPs read from the exported graphs."""

import os

from dip_train.flops import analytic_flops, graph_flops
from dip_train.model import TINY

GOLDEN = os.path.join(os.path.dirname(__file__), "..", "golden")


def test_analytic_flops_match_the_committed_tiny_graphs():
    for b in (1, 8):
        want = analytic_flops(TINY, b)
        assert graph_flops(os.path.join(GOLDEN, f"tiny_fwd_b{b}.onnx")) == want["forward"]
        assert graph_flops(os.path.join(GOLDEN, f"tiny_vjp_b{b}.onnx")) == want["vjp"]
