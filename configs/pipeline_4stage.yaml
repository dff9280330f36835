# yaml-language-server: $schema=connection.schema.json
# A 4-stage pipeline: source, two relays, sink, one stage per PC (paper Fig. 2a).
#
#   0 rpv.sync --FSS--> 1 rpv.source -> 2 rpv.relay -> 3 rpv.relay -> 4 rpv.sink
#
# Each stage adds one frame of lag: the sink processes frame t at FSS t+3 and the
# end-to-end latency is 4 frame times (133 ms at 30 fps). `rpv-conn check` shows it;
# configs/pipeline_4stage_overlap.yaml is the same pipeline with overlapped sending.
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
    inputs:
      in: {from: 1.out}
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8}
  3:
    keyword: rpv.relay
    inputs:
      in: {from: 2.out}
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8}
  4:
    keyword: rpv.sink
    inputs:
      in: {from: 3.out}
