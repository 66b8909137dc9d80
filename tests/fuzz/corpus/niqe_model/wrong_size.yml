%YAML:1.0
---
mu: !!opencv-matrix
   rows: 1
   cols: 3
   dt: d
   data: [ 1., 2., 3. ]
cov: !!opencv-matrix
   rows: 1
   cols: 1
   dt: d
   data: [ 1. ]
