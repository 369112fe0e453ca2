# What stalls cost with and without coordination: the dependency-graph execution (adg) against every robot on
# its own clock (open), without faults and under 3 random stalls (1-8 s each, drawn from the cell's seed), on
# the dock warehouse and on three seeded 20-robot fleets. Needs the execution layer's sim keys (issue 9).
#   python -m sim.sweep studies/faults.yaml           (4 worlds x 2 executions x 2 faults x 3 seeds = 48 cells)
name: faults
worlds:
  - ../worlds/warehouse.json
  - {scenario: warehouse, robots: [20], seeds: [0, 1, 2]}
executions: [adg, open]
faults: [none, "random:3"]
seeds: [0, 1, 2]
