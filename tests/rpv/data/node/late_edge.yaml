# A late edge: frame 30 on 1.out -> 2.in is delivered 50 ms late (1.5 frame times).
cluster: {name: late-edge, frame_rate: 30, sync: 0, frames: 45}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [64], dtype: uint8}}
  2:
    keyword: rpv.sink
    inputs: {in: {from: 1.out, delay: {frames: [30], ms: 50}}}
