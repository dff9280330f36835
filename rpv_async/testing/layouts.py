"""Connection files for the parallel forms, generated for k workers (benchmarks and tests).

Each function returns YAML text; ``loads_connection(text)`` (or writing it to a file for
``rpv-sim``) runs it. Sizes are in pixels, rates in Hz.
"""

from __future__ import annotations

__all__ = ["spatial_yaml", "temporal_burn_yaml"]


def spatial_yaml(workers: int, *, rows: int = 240, cols: int = 320, iterations: int = 2,
                 rounds: int = 96,
                 frame_rate: float = 60.0, frames: int = 120, name: str = "spatial-k",
                 base_port: int | None = None) -> str:
    """Source → ``rpv.split`` into ``workers`` horizontal stripes (margin = ``iterations``,
    the reach of ``heavy``) → one ``rpv.apply fn: heavy`` (cost ``rounds``) per stripe → ``rpv.merge`` →
    ``rpv.record``, under ``complete_queuing`` so each frame is processed whole.

    ``workers`` must divide ``rows``. With 1 worker the layout is the same chain with a 1x1
    grid, so a comparison of k = 1, 2, 4 varies only the parallelism.
    """
    if workers < 1 or rows % workers:
        raise ValueError(f"workers must be >= 1 and divide rows={rows}, got {workers}")
    m = iterations
    th, tw = rows // workers + 2 * m, cols + 2 * m
    port = f", base_port: {base_port}" if base_port is not None else ""
    lines = [
        f"cluster: {{name: {name}, frame_rate: {frame_rate}, sync: 0, frames: {frames}, "
        f"error_mode: complete_queuing{port}}}",
        "nodes:",
        "  0: {keyword: rpv.sync}",
        f"  1: {{keyword: rpv.source, outputs: {{out: {{shape: [{rows}, {cols}]}}}}}}",
        f"  2: {{keyword: rpv.split, args: {{grid: [{workers}, 1], margin: {m}}}, "
        "inputs: {in: {from: 1.out}}, outputs: {"
        + ", ".join(f"t{i}: {{shape: [{th}, {tw}]}}" for i in range(workers)) + "}}",
    ]
    for i in range(workers):
        lines.append(f"  {3 + i}: {{keyword: rpv.apply, args: {{fn: heavy, params: "
                     f"{{iterations: {iterations}, rounds: {rounds}}}}}, inputs: {{in: {{from: 2.t{i}}}}}, "
                     f"outputs: {{out: {{shape: [{th}, {tw}]}}}}}}")
    merge = 3 + workers
    sources = ", ".join(f"{3 + i}.out" for i in range(workers))
    lines.append(f"  {merge}: {{keyword: rpv.merge, inputs: {{in: {{from: [{sources}]}}}}, "
                 f"outputs: {{out: {{shape: [{rows}, {cols}]}}}}}}")
    lines.append(f"  {merge + 1}: {{keyword: rpv.record, inputs: {{in: {{from: {merge}.out}}}}}}")
    return "\n".join(lines) + "\n"


def temporal_burn_yaml(workers: int, *, burn_frames: float = 1.6, frame_rate: float = 30.0,
                       frames: int = 45, name: str = "temporal-k") -> str:
    """Source → ``workers`` ``rpv.burn`` workers sleeping ``burn_frames`` frame times per
    frame (round robin when ``workers >= 2``) → ``rpv.sink`` (a merge input), under
    ``data_missing``. Sleeping, so the result does not depend on free cores."""
    ms = round(1000.0 * burn_frames / frame_rate, 3)
    # k + 2 buffers: each worker holds its input until its call ends (see Plan.warnings).
    rr = f", distribute: round_robin, buffers: {workers + 2}" if workers >= 2 else ""
    lines = [
        f"cluster: {{name: {name}, frame_rate: {frame_rate}, sync: 0, frames: {frames}, "
        "error_mode: data_missing}",
        "nodes:",
        "  0: {keyword: rpv.sync}",
        f"  1: {{keyword: rpv.source, outputs: {{out: {{shape: [64]{rr}}}}}}}",
    ]
    for i in range(workers):
        lines.append(f"  {2 + i}: {{keyword: rpv.burn, args: {{ms: {ms}, mode: sleep}}, "
                     "inputs: {in: {from: 1.out}}, outputs: {out: {shape: [64]}}}")
    sources = ", ".join(f"{2 + i}.out" for i in range(workers))
    lines.append(f"  {2 + workers}: {{keyword: rpv.sink, inputs: {{in: {{from: [{sources}]}}}}}}")
    return "\n".join(lines) + "\n"
