# Temporal data parallelism: frame t goes to worker 2 + (t mod 2); each worker has two
# frame times (it burns 50 ms > one frame time) and the sink merges them back in order.
cluster: {name: temporal, frame_rate: 30, sync: 0, frames: 40}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [64], dtype: uint8, distribute: round_robin, buffers: 4}}
  2:
    keyword: rpv.burn
    args: {ms: 50}
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [64], dtype: uint8}}
  3:
    keyword: rpv.burn
    args: {ms: 50}
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [64], dtype: uint8}}
  4:
    keyword: rpv.sink
    inputs: {in: {from: [2.out, 3.out]}}
