# Tiny run for the workflow test (tests/workflow): coarse grids, same pipeline.
run: {name: test}             # results/test/: never the default run's results/
seed: 1

heterostructure:
  layers:
    - {name: vacuum, thickness_nm: 30.0, eps_r: 1.0}
    - {name: gates, thickness_nm: 10.0, eps_r: 10.0}
    - {name: spacer, thickness_nm: 30.0, eps_r: 10.0}
    - {name: well, thickness_nm: 60.0, eps_r: 16.0}
  gate_layer: gates
  two_deg_depth_nm: 70.0
  dz_nm: 5.0

grid:
  spacing_nm: 10.0
  size_nm: [400.0, 300.0]

poisson:
  workers: 2

trainset:
  n_samples: 1500
  n_shards: 3
  bounds_V: [-1.0, 2.0]       # narrower than the paper's box: enough accepted samples

labels:
  label: model                # the workflow test trains on the model label (default: strict)

svm:
  C_grid: [100.0, 10000.0]
  gamma_grid: [0.1, 0.3]
  class_weight_grid: [balanced]
  cv_max_samples: 1000
  learning_curve_sizes: [600, 1200]
  pitch_check_samples: 15

manybody: {n_orbitals: 10, convergence_orbitals: [6, 10], convergence_refinements: [1]}   # small CI

designs:
  model:
    kind: model
    n_dots: 2
    pitch_nm: 105.0
    plunger_diameter_nm: 70.0
    barrier_width_nm: 15.0
    barrier_length_nm: 120.0
    tables:
      voltages_V: {B0: -2.0, P0: 1.2, B1: 0.72, P1: 1.2, B2: -2.0}
      pitches_nm: [95, 105, 115]
      barrier_V: [0.6, 0.7, 0.8]
      barrier_pitches_nm: [100, 110]
      convergence_barrier_V: [0.72]
      variants: [{plunger_diameter_nm: 60.0}]
      validation_pitches_nm: [100, 108.7]   # between the stack's pitches 95, 105, 115
  plaquette:                  # 2x2 array: solved, tabled and tuned on its lattice
    kind: array
    shape: [2, 2]
    barrier_length_nm: 60.0
    grid: {spacing_nm: 10.0, size_nm: [300.0, 300.0]}
    hubbard: {method: grid}
    lattice_table:
      voltages_V: {BH0_0: -2.0, P0_0: 1.2, BH0_1: 0.6, P0_1: 1.2, BH0_2: -2.0,
                   BH1_0: -2.0, P1_0: 1.2, BH1_1: 0.6, P1_1: 1.2, BH1_2: -2.0,
                   BV0_0: -2.0, BV0_1: -2.0, BV1_0: 0.6, BV1_1: 0.6, BV2_0: -2.0, BV2_1: -2.0}
      barrier_V: [0.5, 0.6]
  experimental:
    kind: image
    image: config/designs/experimental.png
    legend: config/designs/experimental.yaml
    fixed_voltages_V: {B3: -1.0, B4: -1.0, A0: 0.5, A1: 0.5, A2: 0.5, A3: 0.5}
    tables:
      voltages_V: {B0: -2.0, P0: 1.2, B1: 0.6, P1: 1.2, B2: -2.0}
      pitches_nm: [94, 104, 114]

bo:
  n_trials: 12
  n_startup_trials: 5
  pitch_bounds_nm: [95.0, 115.0]
  studies:
    tiny: {design: model, t_target_meV: 0.5, modes: [penalty, constraint], seeds: [0],
           n_trials: 10}   # below bo.n_trials: the per-study override
    tinyRandom: {design: model, t_target_meV: 0.5, sampler: random, baseline: true,
                 n_trials: 4}   # `make baselines` only (tests/workflow)
    plaq: {design: plaquette, t_target_meV: 0.04, tolerance: 0.05, U_target_meV: 9.8,
           U_tolerance: 0.05, detuning_tolerance_meV: 0.004, modes: [constraint], seeds: [0],
           n_trials: 8}       # |t| 0.023 and 0.15 meV at the table's 0.5 and 0.6 V rows

chains:
  chain3: {svm_design: model, n_dots: 3, t_target_meV: 0.3, n_trials: 8, polish_trials: 6}
