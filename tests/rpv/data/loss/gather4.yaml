# Two camera-like sources gathered by one sink; either source may be lost (optional), and
# the sink proceeds with the one that remains (data_missing, min_sources: 1).
cluster: {name: loss-gather4, frame_rate: 30, sync: 0, frames: 150, error_mode: data_missing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    optional: true
    outputs: {out: {shape: [32, 32], dtype: uint8}}
  2:
    keyword: rpv.source
    optional: true
    outputs: {out: {shape: [32, 32], dtype: uint8}}
  3:
    keyword: rpv.sink
    min_sources: 1
    inputs: {in: {from: [1.out, 2.out]}}
