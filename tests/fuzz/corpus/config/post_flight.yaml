name: hall-a-flight-3
log:
  path: ./flight3
  instances: ./instances.json
  map: ~
instances:
  classes:
    - column
    - 'wall'
  max: +0
splat: {iterations: 7e3, background: [0, .5, 1.], resume: true, x: null, y: "1"}
base: &base {a: 1, b: [1, 2]}
derived: *base
multi: |
  line one
  line two
