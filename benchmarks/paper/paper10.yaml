# paper.yaml's flight (the same stages, so the same cache keys up to `fly`), modelling only the
# first 10 detected instances: what one 2-core machine covers.
name: paper10
site: {preset: paper, seed: 1}
instances: {classes: [column, wall], max: 10, fly: all}
fly: {capture: {fps: 1.0}}
splat: {iterations: 7000, downscale: 2}
