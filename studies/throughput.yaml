# The 16-cell study the README's sweep figures are measured on (local --jobs 1 against --jobs 2, Ray against
# the local pool): 4 seeded 4-robot warehouse fleets x VG and OCA x 2 seeds of a 1 cm start noise.
#   python -m sim.sweep studies/throughput.yaml --jobs 1 --force
name: throughput
worlds:
  - {scenario: warehouse, robots: [4], seeds: [0, 1, 2, 3]}
algorithms: [vg, oca]
seeds: [0, 1]
sim: {start_position_noise: 0.01}
