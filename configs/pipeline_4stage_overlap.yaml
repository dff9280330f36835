# yaml-language-server: $schema=connection.schema.json
# The 4-stage pipeline of pipeline_4stage.yaml with `overlap: true` on both relays: each
# relay's DSM sends frame t-1 while its DPM processes frame t (paper 2.2.5). Throughput
# rises when sending takes a large part of a frame time; each overlapping stage costs one
# more frame of lag, so the sink runs 5 frames behind the source (latency 6 frames, 200 ms).
cluster:
  frame_rate: 30
  sync: 0
  frames: 300
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: counter}
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8}
  2:
    keyword: rpv.relay
    overlap: true
    inputs:
      in: {from: 1.out}
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8}
  3:
    keyword: rpv.relay
    overlap: true
    inputs:
      in: {from: 2.out}
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8}
  4:
    keyword: rpv.sink
    inputs:
      in: {from: 3.out}
