# The paper-scale PSNR benchmark (issue 18, docs/pipeline.md "Paper benchmark"): one autonomous
# flight of the whole `paper` hall (27 columns and every wall), one model per instance.
# What a cluster runs: `mavis run benchmarks/paper/paper.yaml --work /shared/paper
# --executor slurm`; on one machine paper10.yaml models the first 10 instances of the same flight.
name: paper
site: {preset: paper, seed: 1}
instances: {classes: [column, wall], max: 0, fly: all}
fly: {capture: {fps: 1.0}}
splat: {iterations: 7000, downscale: 2}
