# The paper's Table 1 claims, measured: VG, CA and OCA on the paper's scenario, the dock warehouse and the
# MAPF benchmark warehouse (10 and 20 agents). results.csv carries, per cell, the planners' path lengths
# (path_length_m) against the VG optimum at the same clearance (optimal_length_m, length_ratio_max), the
# obstacles considered, the path planning time (path_time_s) and the physics verdict.
#   python -m sim.sweep studies/paper.yaml            (12 cells)
name: paper
worlds:
  - ../worlds/paper.json
  - ../worlds/warehouse.json
  - ../worlds/mapf-warehouse-10.json
  - ../worlds/mapf-warehouse-20.json
algorithms: [vg, ca, oca]
