# yaml-language-server: $schema=../connection.schema.json
# Temporal data parallel: the source's output is distributed round robin — frame t goes
# to worker 2 + (t mod 3) — so each worker has 3 frame times (100 ms) per frame. The
# recorder's input gathers the three workers: a *merge* (frame t from exactly one of them),
# processed in frame order; a frame a worker drops is handled by the recorder's error mode.
# The same work on one node: temporal_single.yaml.
cluster: {name: ex-temporal, frame_rate: 30, sync: 0, frames: 60, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: 1}
    outputs: {out: {shape: [96, 128], dtype: uint8, distribute: round_robin, buffers: 5}}
  2: {keyword: rpv.apply, args: {fn: gradient}, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [96, 128]}}}
  3: {keyword: rpv.apply, args: {fn: gradient}, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [96, 128]}}}
  4: {keyword: rpv.apply, args: {fn: gradient}, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [96, 128]}}}
  5:
    keyword: rpv.record
    inputs: {in: {from: [2.out, 3.out, 4.out]}}
