# The paper's sizes: the 150 x 150 x 127 node Poisson grid (4 nm laterally, 1 nm vertically;
# 30 nm vacuum, 10 nm gates, 30 nm spacer, 56 nm substrate) for both designs.
# Run with: make run CONFIG=config/paper.yaml (writes results/paper/, beside the default run)
run: {name: paper}
seed: 0

heterostructure:
  layers:
    - {name: vacuum, thickness_nm: 30.0, eps_r: 1.0}
    - {name: gates, thickness_nm: 10.0, eps_r: 10.0}
    - {name: spacer, thickness_nm: 30.0, eps_r: 10.0}
    - {name: well, thickness_nm: 56.0, eps_r: 16.0}
  gate_layer: gates
  two_deg_depth_nm: 70.0
  dz_nm: 1.0

grid:
  spacing_nm: 4.0
  size_nm: [596.0, 596.0]

poisson:
  workers: 2
  lateral_refine: 1           # the paper's 4 nm grid is the Poisson grid
  richardson: false           # and the paper's plain solve on it

labels:
  label: paper                # train on the paper's criteria as printed (p and mu only)

designs:
  model:
    kind: model
    n_dots: 2
    pitch_nm: 105.0
    plunger_diameter_nm: 70.0
    barrier_width_nm: 15.0
    barrier_length_nm: 120.0
  experimental:
    kind: image
    image: config/designs/experimental.png
    legend: config/designs/experimental.yaml

hubbard:                      # the paper's LCHO: shells n + m <= 4, 5-point matrix elements
  n_shell: 4
  fd_order: 2

bo:                           # the paper's BO: constant penalty, uniform start, 1900 trials,
  n_trials: 1900              # its single-t loss and no plunger correction
  penalty_slope: 0.0
  warm_start_trials: 0
  loss: paper
  pitch_method: translation   # the paper's pitch: the nominal potential's dots moved apart
  equalise_tol_meV: null
  refine: null               # no Newton refinement (the paper)
  studies:
    model: {design: model, t_target_meV: 0.8, modes: [penalty], seeds: [0]}
    experimental: {design: experimental, t_target_meV: 0.2, modes: [penalty], seeds: [0]}

chains:
  chain3: {svm_design: model, n_dots: 3, t_target_meV: 0.1, tolerance: 0.1, n_trials: 1000,
           uniform_barriers: false, mirror_start: false, polish_trials: 0}
