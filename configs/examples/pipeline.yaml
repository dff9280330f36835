# yaml-language-server: $schema=../connection.schema.json
# Pipeline: one stage per node. Each stage runs one frame behind its producer, so the
# result of frame t is ready 3 frame times after capture (100 ms at 30 fps; rpv-conn check).
# The same work on one node: pipeline_single.yaml (fn: blur_edges = gradient(box3(x))).
cluster: {name: ex-pipeline, frame_rate: 30, sync: 0, frames: 60, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: 1}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  2:
    keyword: rpv.apply
    args: {fn: box3}
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  3:
    keyword: rpv.apply
    args: {fn: gradient}
    inputs: {in: {from: 2.out}}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  4:
    keyword: rpv.record
    inputs: {in: {from: 3.out}}
