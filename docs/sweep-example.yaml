# skyform sweep docs/sweep-example.yaml --out sweep-out  (README, "Sweeps and clusters")
name: repulsion-vs-step
suite: seed-10x5
runs: 4
seed: 0
methods: [traditional, improved]
axes:
  params.k_rep: [5, 10, 20]
  params.step: {start: 0.1, stop: 0.2, num: 2}
check: true
heatmap:
  axes: [params.k_rep, params.step]
  metrics: [min_separation_check_m, median_duration_s]
