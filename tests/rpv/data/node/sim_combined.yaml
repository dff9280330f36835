# Both examples in one cluster (one run, one sync PC): the 2-node chain 1 -> 2 and the
# 4-stage pipeline 3 -> 4 -> 5 -> 6. PC 4 has a host, so the edges 3 -> 4 and 4 -> 5 (and
# its control links) are TCP on 127.0.0.1; the rest are Unix sockets. 320x240 YUV422 frames.
cluster: {name: sim-combined, frame_rate: 30, sync: 0, frames: 300, base_port: 49310}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [240, 320, 2], dtype: uint8}}
  2:
    keyword: rpv.sink
    inputs: {in: {from: 1.out}}
  3:
    keyword: rpv.source
    outputs: {out: {shape: [240, 320, 2], dtype: uint8}}
  4:
    keyword: rpv.relay
    host: 127.0.0.1
    inputs: {in: {from: 3.out}}
    outputs: {out: {shape: [240, 320, 2], dtype: uint8}}
  5:
    keyword: rpv.relay
    inputs: {in: {from: 4.out}}
    outputs: {out: {shape: [240, 320, 2], dtype: uint8}}
  6:
    keyword: rpv.sink
    inputs: {in: {from: 5.out}}
