# Fleet size against pass rate and makespan: OCA on the synthetic rack warehouse (6 x 4 racks, 32 m x 20 m)
# with 10 to 100 seeded robots, and on the MAPF benchmark warehouse with its scenario's first 10 and 20 agents.
#   python -m sim.sweep studies/scale.yaml            (14 cells)
name: scale
worlds:
  - {scenario: warehouse, robots: [10, 20, 50, 100], seeds: [0, 1, 2]}
  - ../worlds/mapf-warehouse-10.json
  - ../worlds/mapf-warehouse-20.json
