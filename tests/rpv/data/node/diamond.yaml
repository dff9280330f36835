# Function parallel: the same frame to two relays, gathered by the sink (one input, two
# sources). The sink gets FSS t from both relays and must act on it once.
cluster: {name: diamond, frame_rate: 30, sync: 0, frames: 45}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [32, 32], dtype: uint8}}
  2:
    keyword: rpv.relay
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [32, 32], dtype: uint8}}
  3:
    keyword: rpv.relay
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [32, 32], dtype: uint8}}
  4:
    keyword: rpv.sink
    inputs: {in: {from: [2.out, 3.out]}}
