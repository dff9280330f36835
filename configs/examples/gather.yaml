# yaml-language-server: $schema=../connection.schema.json
# Multi-camera gather (paper Fig. 2c): three cameras into one node, matched by frame
# number. data_missing with min_sources: 2 — at FSS t the node proceeds when two of the
# three cameras have frame t; user sees which are missing in inputs.missing (rpv.record
# reports them) and rpv.join leaves zeros for them.
# The same work on one node: gather_single.yaml (one source writes all three views).
cluster: {name: ex-gather, frame_rate: 30, sync: 0, frames: 60, error_mode: data_missing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: 1}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  2:
    keyword: rpv.source
    args: {pattern: noise, seed: 2}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  3:
    keyword: rpv.source
    args: {pattern: noise, seed: 3}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  4:
    keyword: rpv.join
    min_sources: 2
    inputs: {in: {from: [1.out, 2.out, 3.out]}}
    outputs: {out: {shape: [3, 96, 128], dtype: uint8}}
  5:
    keyword: rpv.record
    inputs: {in: {from: 4.out}}
