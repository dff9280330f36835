# The smallest cluster with small frames: sync, source, sink.
cluster: {name: small, frame_rate: 30, sync: 0, frames: 45}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [64], dtype: uint8}}
  2:
    keyword: rpv.sink
    inputs: {in: {from: 1.out}}
