name: hall-a
site: {preset: paper, seed: 3}       # comment
survey: {voxel: 0.05}
segment: {}
instances: {classes: [column, wall], max: 0, fly: selected}
plan: {scan: {gsd_mm_per_px: 1.5}}
fly: {capture: {fps: 2, subframes: 8, exposure: 0.02}, camera_scale: 0.5}
triage: {}
splat: {iterations: 7000, downscale: 1}
