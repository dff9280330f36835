# Overlap false: PC 2 processes 20 ms and its DSM spends 15 ms sending each frame (dsm_ms),
# 35 ms > one frame time (33.3 ms) unless sending overlaps the next frame's processing.
cluster: {name: overlap-false, frame_rate: 30, sync: 0, frames: 45}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [64], dtype: uint8}}
  2:
    keyword: rpv.burn
    overlap: false
    args: {ms: 20, mode: sleep, dsm_ms: 15}
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [64], dtype: uint8}}
  3:
    keyword: rpv.sink
    inputs: {in: {from: 2.out}}
