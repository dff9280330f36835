# yaml-language-server: $schema=../connection.schema.json
# Spatial data parallel: rpv.split cuts each frame into a 2x2 grid of tiles with a 1-pixel
# margin (box3 reaches one pixel), four workers blur one tile each, rpv.merge puts the tile
# cores back. The user wrote only the per-tile function (args.fn; module:function works).
# The same work on one node: spatial_single.yaml.
cluster: {name: ex-spatial, frame_rate: 30, sync: 0, frames: 60, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: 1}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  2:
    keyword: rpv.split
    args: {grid: [2, 2], margin: 1}
    inputs: {in: {from: 1.out}}
    outputs:
      t0: {shape: [50, 66], dtype: uint8}
      t1: {shape: [50, 66], dtype: uint8}
      t2: {shape: [50, 66], dtype: uint8}
      t3: {shape: [50, 66], dtype: uint8}
  3: {keyword: rpv.apply, args: {fn: box3}, inputs: {in: {from: 2.t0}}, outputs: {out: {shape: [50, 66]}}}
  4: {keyword: rpv.apply, args: {fn: box3}, inputs: {in: {from: 2.t1}}, outputs: {out: {shape: [50, 66]}}}
  5: {keyword: rpv.apply, args: {fn: box3}, inputs: {in: {from: 2.t2}}, outputs: {out: {shape: [50, 66]}}}
  6: {keyword: rpv.apply, args: {fn: box3}, inputs: {in: {from: 2.t3}}, outputs: {out: {shape: [50, 66]}}}
  7:
    keyword: rpv.merge
    inputs: {in: {from: [3.out, 4.out, 5.out, 6.out]}}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  8:
    keyword: rpv.record
    inputs: {in: {from: 7.out}}
