# A 3x3 array on the default stack and grid, solved, tabled and (one seed) tuned on its
# lattice: `make run CONFIG=config/arrays.yaml` writes results/arrays/ and logs/arrays/. Everything not given here is the default run's
# (config/config.yaml); the designs, studies and chains given replace the default ones.
run:
  name: arrays

designs:
  array3x3:                   # 3x3, the same gates: what a larger array costs
    kind: array
    shape: [3, 3]
    barrier_length_nm: 60.0
    grid: {spacing_nm: 5.0, size_nm: [500.0, 500.0]}
    hubbard: {method: grid}   # as the default plaquette's: LCHO is not converged for arrays
    lattice_table:
      voltages_V: {BH0_0: -2.0, P0_0: 1.2, BH0_1: 0.55, P0_1: 1.2, BH0_2: 0.55, P0_2: 1.2,
                   BH0_3: -2.0, BH1_0: -2.0, P1_0: 1.2, BH1_1: 0.55, P1_1: 1.2, BH1_2: 0.55,
                   P1_2: 1.2, BH1_3: -2.0, BH2_0: -2.0, P2_0: 1.2, BH2_1: 0.55, P2_1: 1.2,
                   BH2_2: 0.55, P2_2: 1.2, BH2_3: -2.0, BV0_0: -2.0, BV0_1: -2.0, BV0_2: -2.0,
                   BV1_0: 0.55, BV1_1: 0.55, BV1_2: 0.55, BV2_0: 0.55, BV2_1: 0.55, BV2_2: 0.55,
                   BV3_0: -2.0, BV3_1: -2.0, BV3_2: -2.0}
      barrier_V: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]   # the plungers' correction continues

bo:
  # What a 3x3 study takes: |t| within 5 % on all 12 bonds, detuning <= 0.1 t~. No table row
  # comes within a factor 2 of the target on every bond (its bonds are up to 270x apart), so
  # Newton's basin is widened to start from the closest row.
  refine: {basin: 1000.0}
  equalise_tol_meV: 0.0001      # below the 0.001 meV detuning target
  studies:
    array3x3: {design: array3x3, t_target_meV: 0.01, tolerance: 0.05,
               detuning_tolerance_meV: 0.001, modes: [constraint], seeds: [0], n_trials: 60}
chains: {}
