"""Model cost (``uplift.cost``, ``benchmarks/bench_model.py``): the FLOPs torch's counter
gives for a tiny model against a count by hand from its layer shapes, the mean number of
key-frames per window, the table's per-second figures.

FLOPs are integers (2 per multiply-add), so the counts must agree exactly.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from mocap_pipeline.loader import WindowSpec
from uplift.cost import cost_rows, forward_flops, mean_keyframes, spatial_flops
from uplift.model import ModelConfig, UpliftUpsample

pytestmark = pytest.mark.usefixtures("one_torch_thread")

#: 3 joints, 5 tokens; strided blocks 5 -> 3 (stride 1) -> 1 (stride 3), no padding
TINY = ModelConfig(num_joints=3, tokens=5, d_joint=4, d_temp=8, spatial_blocks=1,
                   temporal_blocks=2, strided_blocks=2, heads=2, mlp_ratio=2.0,
                   drop_path=0.0, strides=(1, 3), paddings=((0, 0), (0, 0)))


def linear(rows: int, n_in: int, n_out: int) -> int:
    return 2 * rows * n_in * n_out


def attention(tokens: int, width: int) -> int:
    """q, k, v (one C -> 3C layer), q k^T and the weights times v over all heads (each
    L x L x C / heads, heads of them), the output projection."""
    return (linear(tokens, width, 3 * width) + 2 * (2 * tokens * tokens * width)
            + linear(tokens, width, width))


def block(tokens: int, width: int, hidden: int) -> int:
    return attention(tokens, width) + linear(tokens, width, hidden) + \
        linear(tokens, hidden, width)


def hand_spatial(frames: int) -> int:
    """The spatial stage of TINY on `frames` frames: joint embedding 2 -> 4 on each of 3
    joints, one block over the 3 joints of a frame (width 4, MLP 8), 3 * 4 -> 8 per frame."""
    return (linear(frames * 3, 2, 4) + frames * block(3, 4, 8) + linear(frames, 12, 8))


def hand_forward() -> int:
    """TINY's forward pass on one window, layer by layer."""
    m, c, hidden, out = 5, 8, 16, 3 * 3
    flops = hand_spatial(m)
    flops += 2 * block(m, c, hidden)                          # two temporal blocks
    flops += linear(m, c, out)                                # the sequence head
    for l_in, l_out in ((5, 3), (3, 1)):                      # strided blocks
        flops += attention(l_in, c) + linear(l_in, c, hidden)  # attention, conv k = 1
        flops += 2 * l_out * (3 * hidden) * c                 # conv k = 3, stride
    return flops + linear(1, c, out)                          # the centre head


def test_counted_flops_equal_a_hand_count_from_the_layer_shapes():
    model = UpliftUpsample(TINY)
    assert forward_flops(model) == hand_forward()
    assert spatial_flops(model) == hand_spatial(1)
    assert spatial_flops(model, 5) == hand_spatial(5)


def test_mean_keyframes_and_the_table_rows():
    """N = 351, s_out = 5: 71 tokens; s_in 5: all; 10: every other token from the centre
    or not (35 or 36); 20: every 4th (18, 18, 18 or 17 by phase). The paper-style count
    replaces the spatial stage of all tokens by that of the key-frames."""
    spec = WindowSpec(351, 5, (5, 10, 20))
    assert [mean_keyframes(spec, s) for s in (5, 10, 20)] == [71.0, 35.5, 17.75]
    assert mean_keyframes(WindowSpec(9, 2, (4,)), 4) == 2.5   # offsets -4..4, phases 0, 2
    model = UpliftUpsample(TINY)
    rows = cost_rows(model, WindowSpec(9, 2, (2, 4)), (2, 4), fps=50.0)
    assert [r.flops for r in rows] == [hand_forward()] * 2
    assert [r.flops_keyframes for r in rows] == [
        hand_forward() - hand_spatial(5) + k * hand_spatial(1) for k in (5, 2.5)]
    assert [(r.passes_per_video_s, r.poses_2d_per_video_s) for r in rows] == \
        [(25.0, 25.0), (25.0, 12.5)]
    assert rows[0].passes_per_s is None and rows[0].poses_per_s is None


def test_bench_model_prints_the_table(capsys):
    path = Path(__file__).parents[1] / "benchmarks" / "bench_model.py"
    spec = importlib.util.spec_from_file_location("bench_model", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--quick", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "| N | s_out | s_in | parameters |" in out and "cpu" in out
    assert len([line for line in out.splitlines() if line.startswith("| 25 | 2 |")]) == 2
